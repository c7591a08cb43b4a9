<?xml version="1.0" encoding="UTF-8" ?>
<!--
  mtd's default Fast DDS profile: reliable writers and readers that repair a
  lost sample within tens of milliseconds instead of seconds.

  Fast DDS 2.14's defaults send a heartbeat every 3 s, so one lost sample of
  the lockstep waits up to 3 s for its repair; at 10 % packet loss that
  declared healthy agents dead at a 5 s agent timeout
  (benchmarks/multihost_speed.py). 100 ms, not less: a 50 ms heartbeat cost
  the loss-free lockstep about 9 % of its steps/s, 100 ms nothing measurable.
  No piggybacked heartbeats: a reliable writer whose history is full (a
  KEEP_LAST 100 lockstep writer is, from its 100th sample on) sends one to
  every reader with every sample, and every reader answers with an ACKNACK:
  a message more each way per delivery, which py-spy put at half of an
  agent's publish time. The periodic 100 ms heartbeat still repairs a lost
  sample, and a reader asks for a gap as soon as a later sample shows it.
  Paired launches (benchmarks/step_cpu.py, 2026-12-17): 6 to 29 % less CPU
  a step in all six pairs; under 10 % loss between hosts repairs wait a
  little longer (benchmarks/multihost_speed.py: 3.2 steps/s against 3.9),
  with the same numbers and no agent lost (docs/benchmarks.md).
  mtd_interfaces.node_main points FASTRTPS_DEFAULT_PROFILES_FILE here unless
  the user set it.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="mtd_lockstep_writer" is_default_profile="true">
      <qos>
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <times>
        <initialHeartbeatDelay><sec>0</sec><nanosec>10000000</nanosec></initialHeartbeatDelay>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
        <nackResponseDelay><sec>0</sec><nanosec>5000000</nanosec></nackResponseDelay>
      </times>
    </data_writer>
    <data_reader profile_name="mtd_lockstep_reader" is_default_profile="true">
      <times>
        <initialAcknackDelay><sec>0</sec><nanosec>5000000</nanosec></initialAcknackDelay>
        <heartbeatResponseDelay><sec>0</sec><nanosec>5000000</nanosec></heartbeatResponseDelay>
      </times>
    </data_reader>
  </profiles>
</dds>
