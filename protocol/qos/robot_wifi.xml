<?xml version="1.0" encoding="UTF-8"?>
<!--
  InsightMap profile for a robot on Wi-Fi (deployment only: tests never load it, they use
  localhost.xml).
  * UDPv4 only (shared memory is useless across hosts), 4 MB socket buffers so a burst of
    1-2 MB samples (64 KB fragments) is not dropped by the kernel.
  * Frames (topic insightmap/frames): BEST_EFFORT, KEEP_LAST 1. A lost or late frame is
    worth nothing once the next one exists; retransmitting it over a lossy link only delays the
    newer one. The server also applies latest-only per session, so this matches end to end.
  * Requests and replies (insightmap/request, insightmap/reply): RELIABLE, KEEP_LAST 16, with a
    fast heartbeat so a lost fragment of a reply is repaired in tens of ms, not seconds.
  * Discovery uses the stock multicast + unicast locators of the robot's network; set
    initialPeersList to the server's address where the network blocks multicast.
  Profile names differ from localhost.xml so both files can be loaded in one process.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>im_wifi_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxMessageSize>65500</maxMessageSize>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="insightmap_robot_wifi">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>im_wifi_udp</transport_id>
        </userTransports>
        <sendSocketBufferSize>4194304</sendSocketBufferSize>
        <listenSocketBufferSize>4194304</listenSocketBufferSize>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>10</sec></leaseDuration>
            <leaseAnnouncement><sec>3</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <data_writer profile_name="insightmap_wifi_reliable_writer">
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>1</sec></max_blocking_time>
        </reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos>
      </topic>
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>5000000</nanosec></nackResponseDelay>
      </times>
    </data_writer>
    <!-- The server's reply writer: one instance for every client (Reply has no key), so KEEP_LAST
         would drop a slow client's unacknowledged reply under a burst; KEEP_ALL, bounded, and a
         client that stops acknowledging blocks a write for at most 200 ms. -->
    <data_writer profile_name="insightmap_wifi_reply_writer">
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>0</sec><nanosec>200000000</nanosec></max_blocking_time>
        </reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
      </qos>
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos>
          <max_samples>16384</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>16384</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>5000000</nanosec></nackResponseDelay>
      </times>
    </data_writer>
    <!-- The server's request reader: the request topic has no key (one instance for every
         client), so KEEP_LAST would let a burst overwrite unread requests; KEEP_ALL, bounded. -->
    <data_reader profile_name="insightmap_wifi_reliable_reader">
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>64</max_instances>
          <max_samples_per_instance>1024</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
      <times>
        <heartbeatResponseDelay><sec>0</sec><nanosec>5000000</nanosec></heartbeatResponseDelay>
      </times>
    </data_reader>

    <data_writer profile_name="insightmap_wifi_frames_writer">
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
    </data_writer>
    <data_reader profile_name="insightmap_wifi_frames_reader">
      <qos>
        <reliability><kind>BEST_EFFORT</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <topic>
        <historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
