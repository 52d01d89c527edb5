# Run config on the Odroid next to the Pixhawk (installed as /etc/offboard/offboard.yaml by
# deploy/install.sh): TELEM2/USB serial at 921600, the Kinect, telemetry for the ground station.
schema: offboard.service/1
vehicle_id: s500-1
vehicle: ../vehicles/s500.yaml
link: {url: "serial:///dev/ttyACM0:921600", target_system: 1, vision_message: odometry, vision_rate_hz: 30,
       mavsdk: auto}   # MAVSDK for actions/parameters where mavsdk 4.x exists (not armhf)
camera: {source: kinect, rate_hz: 30}
estimator: {name: imu}
controller: {name: bsmc}
observer: {name: ndo}
gains: ../gains/thesis.yaml
loop: {rate_hz: 100, realtime_priority: 50}   # SCHED_FIFO for the loop thread when allowed
mission: ../missions/hover.yaml
safety:
  geofence_min_m: [-1.0, -1.0, -0.2]   # z: the floor, with room for estimate noise
  geofence_max_m: [1.0, 1.0, 2.5]
  max_tilt_deg: 30
  hold_after_s: 0.3
  land_after_s: 2.0
telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7447", rate_hz: 100}
commands: {enabled: false}
log: {dir: /var/lib/offboard/flights}
