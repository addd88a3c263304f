<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, ROS 2 Jazzy's) profile: the loop's profile (config/fastdds_profile.xml:
  leaseAnnouncement 0.5 s) with UDPv4 on the loopback interface as the only transport, no
  shared memory, and discovery by unicast to 127.0.0.1 only (no multicast), which keeps the
  nodes' discovery on this host as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST does.

  It takes effect only with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (or SUBNET without
  ROS_STATIC_PEERS): under LOCALHOST, rmw_fastrtps replaces the profile's transports with its
  own shared memory + UDPv4 pair (ros2/rmw_fastrtps, rmw_fastrtps_shared_cpp/src/participant.cpp,
  create_participant: the LOCALHOST case sets use_builtin_transports false and adds a
  SharedMemTransportDescriptor and a UDPv4TransportDescriptor with maxInitialPeersRange 32 and
  127.0.0.1 as initial peer; SUBNET and SYSTEM_DEFAULT leave the XML's settings, SUBNET adds
  the multicast address as an initial peer when static peers are set). Why and the figures:
  doc/robustness.md, "A restarted node that hears nothing".

  The elements (Fast DDS documentation, "XML profiles": "Transport descriptors",
  "Participant profiles" / "Builtin parameters"): interfaceWhiteList limits the transport to
  127.0.0.1; maxInitialPeersRange 32 (rmw_fastrtps's LOCALHOST value) is how many participant
  ports per initial peer are tried, so up to 32 participants per domain on the host;
  a metatrafficUnicastLocatorList given without a multicast list makes Fast DDS create no
  multicast discovery locator; initialPeersList 127.0.0.1 is where announcements go.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>tyre_soil_ros_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="tyre_soil_ros_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>tyre_soil_ros_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
