# Run config of `offboard demo --profile px4-sih` (its default there): the demo's own pipeline
# (virtual Kinect -> detection -> IMU Kalman -> NDO + backstepping/SMC) on a vehicle whose
# attitude loop is PX4 v1.16's factory cascade. As demo.yaml, with the gains that lead the
# disturbance estimate over that loop's lag (gains/px4sih.yaml) and PX4's own tilt limit
# (MPC_TILTMAX_AIR, 45 deg): the thesis gust on SIH's 1.0 kg vehicle asks for 34 deg at its peaks.
schema: offboard.service/1
vehicle_id: s500-demo
vehicle: ../vehicles/s500.yaml
gains: ../gains/px4sih.yaml
link: {url: "udpin://127.0.0.1:14547", target_system: 8, vision_message: odometry, vision_rate_hz: 30}
camera: {source: synthetic, rate_hz: 30, pos_sigma_m: 0.01}   # frame_port: chosen by the demo
estimator: {name: imu}
controller: {name: bsmc}
observer: {name: ndo}
loop: {rate_hz: 100, realtime_priority: 50}   # SCHED_FIFO for the loop thread when allowed
mission: ../missions/ch3-circle.yaml
safety: {hold_after_s: 0.3, land_after_s: 2.0, max_tilt_deg: 45}
telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7457", rate_hz: 100}
commands: {enabled: false}
log: {dir: ../../out/flights}
