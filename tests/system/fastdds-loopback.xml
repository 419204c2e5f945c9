<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS (rclpy's rmw_fastrtps_cpp) in the system tests: UDP on the loopback interface
     only, plus shared memory between Fast DDS processes; no other transport. The tests also
     run inside a loopback-only network namespace (launch-scripts/in-netns), which is the hard
     guarantee that no packet leaves the machine; this keeps Fast DDS from even trying.
     Selected by FASTDDS_DEFAULT_PROFILES_FILE (tests/system/rclpy_harness.py). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="loopback_only" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_loopback</transport_id>
          <transport_id>shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
