//! Sample values shared by the tests, chosen so that every field is non-zero and every
//! alignment rule of CDR is exercised (a `uint8` before `uint32` arrays, a `uint64` after a
//! string). `golden/make_golden.py` builds the same values with an independent CDR
//! implementation (Cyclone DDS's Python IDL); keep the two in step.

#![allow(dead_code)]

use pendulum_msgs::*;

pub fn time() -> Time {
    Time {
        sec: 1_700_000_123,
        nanosec: 456_789_000,
    }
}

pub fn header() -> Header {
    Header {
        stamp: time(),
        frame_id: "triple".into(),
    }
}

pub fn rcp_sample() -> RcpSample {
    RcpSample {
        header: header(),
        sequence: 42,
        unit_time_us: 1_234_567_890_123,
        status: RcpSample::STATUS_ARMED | RcpSample::STATUS_LATE_COMMAND,
        last_command_sequence: 41,
        encoder: [100, -2000, 3, -4, 5, 6, 7, -2_147_483_648],
        adc: [0, 1, 2047, 4095, 10, 20, 30, 40],
        digital_in: 0xA5,
        capture_period_us: [1000, 2000, 0, 4],
        capture_high_us: [500, 250, 0, 1],
    }
}

pub fn rcp_command() -> RcpCommand {
    RcpCommand {
        header: header(),
        sequence: 7,
        answers_sample: 42,
        flags: RcpCommand::FLAG_ARM,
        pwm: [0.5, -0.25, 0.0, 1.0, -1.0, 0.125, 0.75],
        bldc: [-0.5, 0.0625],
        dac: [1.5, -10.0, 10.0, 0.0],
        digital_out: 0x3C,
        frequency_hz: [40000.0, 0.0, 1000.5, 1.0],
    }
}

pub fn joint_state() -> JointState {
    JointState {
        header: header(),
        name: vec![
            "cart".into(),
            "theta1".into(),
            "theta2".into(),
            "theta3".into(),
        ],
        position: vec![0.01, -3.25, 0.5, -0.25],
        velocity: vec![0.1, 2.0, -1.0, 0.0],
        effort: vec![1.0],
    }
}

pub fn clock() -> Clock {
    Clock { clock: time() }
}

pub fn diagnostic_array() -> DiagnosticArray {
    DiagnosticArray {
        header: header(),
        status: vec![DiagnosticStatus {
            level: DiagnosticStatus::WARN,
            name: "pendulum_sim: rcp".into(),
            message: "1 bad command".into(),
            hardware_id: "sim".into(),
            values: vec![KeyValue::new("bad_commands", 1), KeyValue::new("late", 0)],
        }],
    }
}

pub fn plan() -> Plan {
    Plan {
        header: header(),
        rig_name: "triple-table2".into(),
        rig_hash: "0123456789abcdef".into(),
        from_equilibrium: "down-down-down".into(),
        to_equilibrium: "up-up-up".into(),
        scheme: "hermite-simpson".into(),
        input_weight: 0.1,
        intervals: 1,
        status: "converged".into(),
        usable: true,
        duration: 2.5,
        state_dim: 2,
        input_dim: 1,
        times: vec![0.0, 1.25, 2.5],
        states: vec![0.0, -3.0, 0.1, -1.5, 0.0, 0.0],
        inputs: vec![1.0, -2.5, 0.0],
        gains: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        final_gain: vec![7.0, -8.0],
        problem_json: "{\"from\":\"down-down-down\"}".into(),
    }
}

pub fn controller_status() -> ControllerStatus {
    ControllerStatus {
        header: header(),
        mode: "two-dof".into(),
        plan_time: 1.25,
        plan_duration: 3.8,
        tracking_error: 0.0125,
        u: -4.5,
        armed: true,
        reason: "start requested".into(),
    }
}

pub fn string() -> StringMsg {
    StringMsg {
        data: "start".into(),
    }
}

pub fn tf_message() -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: header(),
            child_frame_id: "link1".into(),
            transform: Transform {
                translation: Vector3 {
                    x: 0.1,
                    y: 0.0,
                    z: 0.05,
                },
                rotation: Quaternion {
                    x: 0.0,
                    y: 0.38268343236508984,
                    z: 0.0,
                    w: 0.9238795325112867,
                },
            },
        }],
    }
}
