cmake_minimum_required(VERSION 3.21)
project(quad_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/QuadState.msg"
  "msg/ControlInput.msg"
  "msg/AttitudeAltitudeReference.msg"
  "msg/Disturbance.msg"
  "msg/AttitudeAltitudeReferenceBlock.msg"
  "msg/DisturbanceBlock.msg"
  "msg/ControllerStatus.msg"
  "msg/PlantStatus.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
