# Run config of `offboard demo`: the simulated vehicle (instance 7) on loopback, its virtual
# Kinect through the full vision pipeline, telemetry to a local ground station.
schema: offboard.service/1
vehicle_id: s500-demo
vehicle: ../vehicles/s500.yaml
gains: ../gains/thesis.yaml
link: {url: "udpin://127.0.0.1:14547", target_system: 8, vision_message: odometry, vision_rate_hz: 30}
camera: {source: synthetic, rate_hz: 30, pos_sigma_m: 0.01}   # frame_port: chosen by the demo
estimator: {name: imu}
controller: {name: bsmc}
observer: {name: ndo}
loop: {rate_hz: 100, realtime_priority: 50}   # SCHED_FIFO for the loop thread when allowed
mission: ../missions/ch3-circle.yaml
safety: {hold_after_s: 0.3, land_after_s: 2.0}
telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7457", rate_hz: 100}
commands: {enabled: false}
log: {dir: ../../out/flights}
