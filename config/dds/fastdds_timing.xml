<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS timing for the suite's graphs (loaded through FASTRTPS_DEFAULT_PROFILES_FILE,
  which scripts/env.sh exports unless it is set already; docs/deployment.md, Timing, and
  docs/performance.md, The main job). Only three timings change; QoS, transports and
  discovery range stay rmw's.

  participant: a process that starts after another one learns of it from that one's next
  announcement. Fast DDS announces 5 times at 0.1 s after its start, then every 3 s, so a
  graph whose processes start over a second or two waited up to 3 s per late start. Here:
  10 initial announcements at 50 ms, then every 0.5 s (a few hundred bytes per participant).

  data_writer: a reliable writer learns that its last samples arrived from the readers'
  acknowledgements, which answer its heartbeats. Fast DDS sends one every 3 s by default, so
  a node waiting at exit for its last messages to be acknowledged waited up to 3 s. Here:
  every 0.1 s (a heartbeat is one small submessage per matched reader).

  data_writer, nack suppression: after a reliable writer sends a sample it ignores negative
  acknowledgements of it for this long. Fast DDS's default of 0 arms a timer that expires at
  once for every sample sent to every reader, so its event thread woke for each one: the
  plant's and the controller's loop took 18-20 % more CPU (bench/dds_timing.py). Here:
  10 ms; a sample lost on the way (a full shared-memory port, a lossy link) is then repaired
  at most 10 ms later.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="quad_participant_timing" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="quad_writer_timing" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      <nackSupressionDuration><sec>0</sec><nanosec>10000000</nanosec></nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
