# `offboard demo --profile px4-sih --config mission_configs/flight/demo-px4sih-px4.yaml`: the
# chapter-3 circle flown on PX4's own (EKF2-like, drifting) local position, as on the recorded
# PX4 SIH flights: no camera, nothing forwarded to PX4, the fence widened as on those flights
# (the estimate wanders up to a metre from the truth).
schema: offboard.service/1
vehicle_id: s500-demo
vehicle: ../vehicles/s500.yaml
gains: ../gains/px4sih.yaml
link: {url: "udpin://127.0.0.1:14547", target_system: 8, vision_message: none}
camera: {source: px4}
estimator: {name: imu}
controller: {name: bsmc}
observer: {name: ndo}
loop: {rate_hz: 100, realtime_priority: 50}
mission: ../missions/ch3-circle.yaml
safety:
  geofence_min_m: [-3.0, -3.0, -1.0]
  geofence_max_m: [3.0, 3.0, 3.0]
  hold_after_s: 0.3
  land_after_s: 2.0
  max_tilt_deg: 45   # PX4's MPC_TILTMAX_AIR
telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7457", rate_hz: 100}
commands: {enabled: false}
log: {dir: ../../out/flights}
