rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    cctm.arm_config: config/arms/helical_50mm.yaml
  duration:
    nanoseconds: 15343111429
  files:
  - duration:
      nanoseconds: 15343111429
    message_count: 8621
    path: helical_50mm_sweep.mcap
    starting_time:
      nanoseconds_since_epoch: 1797306911228886875
  message_count: 8621
  relative_file_paths:
  - helical_50mm_sweep.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797306911228886875
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 467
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
  - message_count: 114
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
        1\n- avoid_ros_namespace_conventions: false\n  deadline: {nsec: 4294967295,
        sec: 2147483647}\n  depth: 0\n  durability: 2\n  history: 3\n  lifespan: {nsec:
        4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 156
    topic_metadata:
      name: /equilibrium/backbone
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 1\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: geometry_msgs/msg/PoseArray
      type_description_hash: 
        RIHS01_af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0
  - message_count: 155
    topic_metadata:
      name: /equilibrium/markers
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 1\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: visualization_msgs/msg/MarkerArray
      type_description_hash: 
        RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf
  - message_count: 1428
    topic_metadata:
      name: /equilibrium/state
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: cctm_msgs/msg/EquilibriumState
      type_description_hash: 
        RIHS01_b42556eb72830d6643ecf362a034409d4541841051c1e7e491e48b2b71c0dea5
  - message_count: 155
    topic_metadata:
      name: /equilibrium/tip
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 1\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 1423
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
  - message_count: 1423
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
  - message_count: 151
    topic_metadata:
      name: /regulators/m1/setpoint
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1\n- avoid_ros_namespace_conventions:
        false\n  deadline: {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability:
        2\n  history: 3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness:
        1\n  liveliness_lease_duration: {nsec: 4294967295, sec: 2147483647}\n  reliability:
        1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  - message_count: 1424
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
  - message_count: 151
    topic_metadata:
      name: /regulators/m2/setpoint
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1\n- avoid_ros_namespace_conventions:
        false\n  deadline: {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability:
        2\n  history: 3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness:
        1\n  liveliness_lease_duration: {nsec: 4294967295, sec: 2147483647}\n  reliability:
        1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  - message_count: 1423
    topic_metadata:
      name: /regulators/m3/pressure
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  - message_count: 151
    topic_metadata:
      name: /regulators/m3/setpoint
      offered_qos_profiles: "- avoid_ros_namespace_conventions: false\n  deadline:
        {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability: 2\n  history:
        3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness: 1\n  liveliness_lease_duration:
        {nsec: 4294967295, sec: 2147483647}\n  reliability: 1\n- avoid_ros_namespace_conventions:
        false\n  deadline: {nsec: 4294967295, sec: 2147483647}\n  depth: 0\n  durability:
        2\n  history: 3\n  lifespan: {nsec: 4294967295, sec: 2147483647}\n  liveliness:
        1\n  liveliness_lease_duration: {nsec: 4294967295, sec: 2147483647}\n  reliability:
        1"
      serialization_format: cdr
      type: sensor_msgs/msg/FluidPressure
      type_description_hash: 
        RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
  version: 8
