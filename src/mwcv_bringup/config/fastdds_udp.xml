<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for a graph split over hosts (mwcv up GRAPH --hosts two_hosts; docs/two_hosts.md).
     * UDPv4 only: no shared memory. /dev/shm is shared by all network namespaces of a machine, so
       with the SHM transport on, data between "hosts" would bypass the veth. The orchestrator also
       sets FASTDDS_BUILTIN_TRANSPORTS=UDPv4 (either alone turns SHM off under
       ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET; under LOCALHOST rmw_fastrtps ignores both).
     * The same fast discovery of late joiners as config/fastdds.xml. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>mwcv_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="mwcv_participant_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>mwcv_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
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
