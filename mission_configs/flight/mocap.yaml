# Run config for a lab on motion capture (OptiTrack, Vicon): the bridge publishes offboard.mocap/1
# fixes on Zenoh (docs/tools/mocap.md); the service fuses them like the Kinect's and forwards them
# to PX4 as ODOMETRY. Try it on the simulated vehicle:
#   offboard sitl --instance 0 --truth-port 15600 &
#   offboard mocap replay sitl:15600 --key mocap/s500-1 --noise-m 0.005 --latency-s 0.02 &
#   offboard run --config mission_configs/flight/mocap.yaml
schema: offboard.service/1
vehicle_id: s500-1
vehicle: ../vehicles/s500.yaml
gains: ../gains/thesis.yaml
link: {url: "udpin://127.0.0.1:14540", target_system: 1, vision_message: odometry, vision_rate_hz: 30}
camera: {source: zenoh, key: mocap/s500-1, endpoint: "tcp/127.0.0.1:7450", clock: synced,
         max_age_s: 0.2, pos_sigma_m: 0.01}
estimator: {name: imu}
controller: {name: bsmc}
observer: {name: ndo}
loop: {rate_hz: 100, realtime_priority: 50}
mission: ../missions/ch3-circle.yaml
safety: {hold_after_s: 0.3, land_after_s: 2.0}
telemetry: {enabled: true, endpoint: "tcp/127.0.0.1:7447", rate_hz: 100}
commands: {enabled: false}
log: {dir: ../../out/flights}
