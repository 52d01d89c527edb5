# Run config for the simulated vehicle on loopback (`offboard sitl`, `offboard demo`).
schema: offboard.service/1
vehicle_id: s500-sim
vehicle: ../vehicles/s500.yaml
link: {url: "udpin://127.0.0.1:14540", target_system: 1, vision_message: odometry, vision_rate_hz: 30}
camera: {source: synthetic, rate_hz: 30}
estimator: {name: imu}
controller: {name: bsmc}
observer: {name: ndo}
gains: ../gains/thesis.yaml
loop: {rate_hz: 100, realtime_priority: 50}   # SCHED_FIFO for the loop thread when allowed
mission: ../missions/ch3-circle.yaml
safety:
  geofence_min_m: [-1.0, -1.0, -0.2]   # z: the floor, with room for estimate noise
  geofence_max_m: [1.0, 1.0, 2.5]
  max_tilt_deg: 35
  thrust_min_n: 0.5
  thrust_max_n: 28.0
  hold_after_s: 0.3
  land_after_s: 2.0
telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7447", rate_hz: 100}
commands: {enabled: false}
log: {dir: ../../out/flights}
