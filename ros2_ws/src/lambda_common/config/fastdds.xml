<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS defaults for every DataWriter of the stack (tools/env.sh points
     FASTRTPS_DEFAULT_PROFILES_FILE here). The QoS a node asks for (history, depth,
     reliability, durability) still applies on top; this sets what ROS 2 has no QoS for.
     heartbeatPeriod: a reliable writer announces what it has sent every 100 ms instead
     of Fast DDS's 3 s, so a sample lost on a link is repaired within a few hundred
     milliseconds, not seconds (docs/known-issues.md, Middleware). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="lambda_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
