rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 6499836955
  files:
  - duration:
      nanoseconds: 6499836955
    message_count: 2798
    path: episode_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000004775410
  message_count: 2798
  relative_file_paths:
  - episode_0.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000004775410
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1301
    topic_metadata:
      name: /follower/joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1301
    topic_metadata:
      name: /leader/joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 196
    topic_metadata:
      name: /camera/front/image/compressed
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  version: 9
