rosbag2_bagfile_information:
  compression_format: zstd
  compression_mode: file
  custom_data: null
  duration:
    nanoseconds: 11990000000
  files:
  - duration:
      nanoseconds: 11990000000
    message_count: 1680
    path: collision_monitor_costmap.mcap.zstd
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 1680
  relative_file_paths:
  - collision_monitor_costmap.mcap.zstd
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 240
    topic_metadata:
      name: /local_costmap/costmap
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav2_msgs/msg/Costmap
      type_description_hash: 
        RIHS01_d51bf7aecafdbb3f8f98215de648abe6d53f8db69156d6e143125d2ad2bf0027
  - message_count: 240
    topic_metadata:
      name: /cmd_vel
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Twist
      type_description_hash: 
        RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a
  - message_count: 1200
    topic_metadata:
      name: /clock
      offered_qos_profiles: []
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  version: 9
