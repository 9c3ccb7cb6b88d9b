rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    cctm.arm_config: config/arms/planar_50mm.yaml
  duration:
    nanoseconds: 11874416770
  files:
  - duration:
      nanoseconds: 11874416770
    message_count: 5181
    path: planar_50mm_sweep.mcap
    starting_time:
      nanoseconds_since_epoch: 1797064397761349723
  message_count: 5181
  relative_file_paths:
  - planar_50mm_sweep.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797064397761349723
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 351
    topic_metadata:
      name: /camera/tags
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: cctm_msgs/msg/TagObservations
      type_description_hash: 
        RIHS01_d2e235210416b3b50d2a3719d1c3d79177c5c62bc9b0e98f362d9e3aaadbc2a5
  - message_count: 48
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1\n- avoid_ros_namespace_conventions:
        false\n  deadline: {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability:
        2\n  history: 3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness:
        1\n  liveliness_lease_duration: {nsec: 4294967295, sec: 2147483647}\n  reliability:
        1\n- avoid_ros_namespace_conventions: false\n  deadline: {nsec: 4294967295,
        sec: 2147483647}\n  depth: 0\n  durability: 2\n  history: 3\n  lifespan: {nsec:
        4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1\n- avoid_ros_namespace_conventions:
        false\n  deadline: {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability:
        2\n  history: 3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness:
        1\n  liveliness_lease_duration: {nsec: 4294967295, sec: 2147483647}\n  reliability:
        1"
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 1146
    topic_metadata:
      name: /equilibrium/state
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: cctm_msgs/msg/EquilibriumState
      type_description_hash: 
        RIHS01_b7269218ccbf8d0fa8a5b6ec87ea99a1d382617cfa793fe79818ef6ea804b249
  - message_count: 1146
    topic_metadata:
      name: /equilibrium/twist
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 1144
    topic_metadata:
      name: /regulators/m1/pressure
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  - message_count: 101
    topic_metadata:
      name: /regulators/m1/setpoint
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  - message_count: 1144
    topic_metadata:
      name: /regulators/m2/pressure
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  - message_count: 101
    topic_metadata:
      name: /regulators/m2/setpoint
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  version: 8
