<?xml version="1.0" encoding="UTF-8"?>
<!-- Faster participant discovery on one host: 10 initial announcements 50 ms apart and a
     0.5 s lease announcement (docs/DESIGN.md §5: worst-case discovery ≈2.8 s → ≈0.5 s).
     Used by the tests and `delay-rl bringup` through FASTRTPS_DEFAULT_PROFILES_FILE. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="delay_rl_fast_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          <leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
