<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile that dcreact run, dcreact bench and the tests use when no profile file of the user's is set
     (FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE). Only the participant announcements change:
     a participant whose first announcements went out before another process's participant existed was
     otherwise found at its next periodic announcement, 3 s later (measured: the suite's start-up took 3.9 s
     instead of 2.0 s in most runs). Every 0.5 s, to at most 32 local ports, costs nothing on one host.
     Use it with ros2 run too:
       export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/dcreact_ros/config/fastdds_discovery.xml -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="dcreact_discovery" is_default_profile="true">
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
</profiles>
