<?xml version="1.0" encoding="UTF-8" ?>
<!--
  mtd's default Fast DDS profile: reliable writers and readers that repair a
  lost sample within tens of milliseconds instead of seconds.

  Fast DDS 2.14's defaults send a heartbeat every 3 s, so one lost sample of
  the lockstep waits up to 3 s for its repair; at 10 % packet loss that
  declared healthy agents dead at a 5 s agent timeout
  (benchmarks/multihost_speed.py). 100 ms, not less: a 50 ms heartbeat cost
  the loss-free lockstep about 9 % of its steps/s, 100 ms nothing measurable.
  Piggybacked heartbeats stay on (turning them off was reverted, docs/benchmarks.md): a reliable writer whose history is full (a
  KEEP_LAST 100 lockstep writer is, from its 100th sample on) sends one to
  every reader with every sample, and every reader answers with an ACKNACK:
  a message more each way per delivery. The periodic 100 ms heartbeat still
  repairs a lost sample. Without them (docs/benchmarks.md, "One-time
  studies"): loss-free, a quarter or more less CPU a step
  (step_cpu.py, in the tree at d1f2381) and 1 to 22 % more steps/s (distributed_speed.py) in
  alternating pairs; at 10 % loss between hosts 2 to 13 % fewer steps/s in
  three pairs (multihost_speed.py, its against option), no agent lost, the
  same numbers.
  Participants announce themselves every second (Fast DDS: every 3 s). On
  localhost a participant that came first was found by a newcomer only at its
  next announcement in more than half the trials, 2.3 s late (the newcomer's own
  initial announcements, even 20 of them, did not help), so a live view or a
  stranger there before a short run could miss it. With 1 s: found within
  0.36 s in 20 of 20 (benchmarks/discovery.py, in the tree at d1f2381;
  docs/benchmarks.md, "One-time studies").
  mtd_interfaces.node_main points FASTRTPS_DEFAULT_PROFILES_FILE here unless
  the user set it.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="mtd_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>1</sec><nanosec>0</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="mtd_lockstep_writer" is_default_profile="true">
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
