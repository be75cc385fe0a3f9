<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14, ROS 2 Jazzy) participant profile of the esail service: every UDP socket
  on the loopback interface only, discovery by unicast to 127.0.0.1, shared memory for
  local data. Used by `esail launch` (unless --network), the tests and the benchmarks:
    FASTRTPS_DEFAULT_PROFILES_FILE=<this file> ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
  (SYSTEM_DEFAULT: rmw_fastrtps leaves transports and peers to this profile; LOCALHOST
  would add a transport of its own bound to every interface). See docs/network.md.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>esail_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- initial peers are tried on the ports of participant ids 0..31 (default 4):
             a run has a simulator, a controller, a recorder, the launcher and tools -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>esail_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="esail_loopback" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <!-- a participant learns of another from that one's announcements: with
                 unicast discovery a newcomer waits for the next periodic one (default
                 every 3 s); 0.5 s on loopback costs nothing and finds peers in < 1 s -->
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
          <!-- an explicit unicast metatraffic locator and no multicast one: no socket
               joins the discovery multicast group -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>esail_udp_loopback</transport_id>
          <transport_id>esail_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
