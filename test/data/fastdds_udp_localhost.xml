<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS without its shared-memory transport: UDPv4 on the loopback interface only
     (test_safety_ros.py's hung controller; used with ROS_AUTOMATIC_DISCOVERY_RANGE=
     SYSTEM_DEFAULT, since rmw_fastrtps's LOCALHOST range adds shared memory itself). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="udp_localhost" is_default_profile="true">
      <rtps>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <userTransports><transport_id>udp_localhost</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
