<?xml version="1.0" encoding="UTF-8"?>
<!--
  InsightMap endpoint profiles used with the localhost participant profile (localhost.xml), loaded
  beside it by protocol::qos_set("localhost"). Only data_writer / data_reader profiles here.

  Why not the generic insightmap_reliable_* of localhost.xml for everything: those keep the last 16
  samples per instance. The request topic has no key, so the server's reader holds ONE instance
  for all clients: a burst of more than 16 requests from several clients would overwrite unread
  ones. The server therefore reads requests KEEP_ALL (bounded by resource limits, so a flood is
  pushed back to the writers by reliability instead of growing without bound), and clients write
  KEEP_ALL so a burst of their own requests is never replaced before it is acknowledged.
  Replies are keyed by client_id. They are KEEP_ALL too: with KEEP_LAST a fast server answering a
  client's batch of 100 questions would overwrite replies the client had not acknowledged yet.
  A client that stops acknowledging holds at most 256 replies (64 clients' worth of instances); after that a write blocks for at
  most 200 ms and fails (the server logs it), so one dead client cannot stall the scheduler.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="insightmap_request_writer">
      <qos>
        <reliability>
          <kind>RELIABLE</kind>
          <max_blocking_time><sec>5</sec></max_blocking_time>
        </reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>ASYNCHRONOUS</kind></publishMode>
      </qos>
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos>
          <max_samples>256</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>256</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_writer>
    <data_reader profile_name="insightmap_request_reader">
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>1024</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_reader>
    <data_writer profile_name="insightmap_reply_writer">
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
    </data_writer>
    <data_reader profile_name="insightmap_reply_reader">
      <qos>
        <reliability><kind>RELIABLE</kind></reliability>
        <durability><kind>VOLATILE</kind></durability>
      </qos>
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos>
          <max_samples>1024</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>1024</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
