<?xml version="1.0" encoding="UTF-8"?>
<!--
  InsightMap's ROS 2 topics (insightmap-ros2, docs/ros2.md): ROS 2's two standard QoS profiles as
  rclcpp defines them, and a participant for a robot's network.
  * ros2_sensor_data_writer/reader: rmw_qos_profile_sensor_data: BEST_EFFORT, KEEP_LAST 5, VOLATILE.
    Images (colour, depth, the published map).
  * ros2_default_writer/reader: rmw_qos_profile_default: RELIABLE, KEEP_LAST 10, VOLATILE.
    CameraInfo, Odometry / PoseStamped, the instruction, the action, Twist.
  * historyMemoryPolicy PREALLOCATED_WITH_REALLOC as rmw_fastrtps uses: Image data is an unbounded
    sequence, so samples cannot be preallocated at their maximum size.
  * Participant insightmap_ros2: Fast DDS's stock transports (UDPv4 + shared memory, multicast
    discovery), what a ROS 2 node with rmw_fastrtps_cpp uses out of the box. Tests do not use it:
    they create the participant from localhost.xml and take only the endpoint profiles from here.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="insightmap_ros2">
      <rtps>
        <name>insightmap_ros2</name>
      </rtps>
    </participant>

    <data_writer profile_name="ros2_sensor_data_writer">
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>5</depth></historyQos>
      </topic>
    </data_writer>
    <data_reader profile_name="ros2_sensor_data_reader">
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>5</depth></historyQos>
      </topic>
    </data_reader>

    <data_writer profile_name="ros2_default_writer">
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>10</depth></historyQos>
      </topic>
    </data_writer>
    <data_reader profile_name="ros2_default_reader">
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>10</depth></historyQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
