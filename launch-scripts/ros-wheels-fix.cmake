# Injected into the build of msgs/ (pendulum_msgs) against the ROS 2 Jazzy wheels from PyPI
# (CMAKE_PROJECT_INCLUDE, see launch-scripts/build-pendulum-msgs); a build against a ROS 2
# installation does not need it.
#
# The wheels were built in a manylinux image whose Python is /opt/python/cp311-cp311, and the
# exported CMake targets of every message package (e.g. std_msgs::std_msgs__rosidl_generator_py)
# still name its include directories: Python's headers and numpy's. CMake refuses to generate
# when an imported target names a directory that does not exist. At the end of the configure
# step, before generation, this replaces the two directories in every imported target by the
# ones of the Python that runs the build.
function(_pendulum_fix_wheel_include_dirs)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  set(build_python "/opt/python/cp311-cp311")
  get_directory_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  foreach(t IN LISTS targets)
    get_target_property(dirs ${t} INTERFACE_INCLUDE_DIRECTORIES)
    if(dirs AND dirs MATCHES "${build_python}/")
      string(REPLACE "${build_python}/include/python3.11" "${Python3_INCLUDE_DIRS}" dirs "${dirs}")
      string(REPLACE "${build_python}/lib/python3.11/site-packages/numpy/_core/include"
        "${Python3_NumPy_INCLUDE_DIRS}" dirs "${dirs}")
      set_target_properties(${t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${dirs}")
    endif()
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _pendulum_fix_wheel_include_dirs)
