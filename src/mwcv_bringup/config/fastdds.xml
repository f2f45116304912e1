<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile used by every process the orchestrator starts.
     Transports are left to rmw_fastrtps: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST it
     configures shared memory + loopback UDP itself and ignores transports given here (checked:
     FASTDDS_BUILTIN_TRANSPORTS=UDPv4 and an XML UDPv4-only profile both still map /dev/shm).
     The orchestrator removes the segments a killed node leaves behind (its own only: launch/shm.py).
     * Faster discovery of late joiners (measured: ~3 s with defaults, 0.25-0.5 s with this):
       five initial announcements every 100 ms, then a 0.5 s announcement period. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="mwcv_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>5</count>
            <period><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          <leaseDuration><sec>10</sec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
