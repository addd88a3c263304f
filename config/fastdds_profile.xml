<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, ROS 2 Jazzy's) profile of the loop's nodes: bringup and the launch files set
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is set already. It changes one
  setting of every participant (the default participant profile); the rest keep Fast DDS's
  and rmw_fastrtps's defaults. Why and the figures: doc/robustness.md, "Start-up and restart
  time".

  leaseAnnouncement: the period of a participant's announcements (DATA(p)) after its initial
  ones; Fast DDS's default is 3 s, leaseDuration's default 20 s (Fast DDS documentation,
  "Discovery" / "General Discovery Settings" and the XML <discovery_config> element). A node
  started again is matched only once the running nodes have announced themselves to it, up to
  one period after its start: 0.5 s here instead of 3 s.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="tyre_soil_ros_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
