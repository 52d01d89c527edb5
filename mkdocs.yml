site_name: offboard
site_description: Observer-based offboard flight for PX4 quadrotors positioned by a Kinect RGB-D camera
docs_dir: docs
site_dir: out/site
theme:
  name: mkdocs
strict: true
validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
exclude_docs: |
  gen_reference.py
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - Development: development.md
  - Guide:
      - Simulation: guide/simulation.md
      - Kernel observer and tables: guide/kdo.md
      - Kinect positioning: guide/vision.md
      - Simulated PX4 vehicle: guide/sitl.md
      - Flight service and deployment: guide/service.md
      - Telemetry and ground station: guide/ground.md
      - Identification: guide/identify.md
      - Tuning and sweeps: guide/tuning.md
  - Tools:
      - PX4 ULogs and compare: tools/ulog.md
      - Motion capture: tools/mocap.md
      - Live Foxglove: tools/foxglove.md
  - Simulator:
      - What it models of PX4: simulator/px4-fidelity.md
      - The px4-sih profile: simulator/px4-sih-profile.md
  - Operations:
      - PX4: operations/px4.md
      - Command security: operations/command-security.md
      - Child processes and signals: operations/processes.md
      - Serial link: operations/serial-link.md
      - Watching a flight: operations/ground-station.md
      - What aborts a flight: operations/safety.md
  - Reference:
      - CLI: reference/cli.md
      - CLI errors: reference/cli-errors.md
      - Run config: reference/config.md
      - Telemetry v1: reference/telemetry.md
      - Flight log v1: reference/flightlog.md
  - Design:
      - Frames and units: design/frames.md
      - Model: design/model.md
      - Control and observers: design/control.md
      - Kernel observer: design/kdo.md
  - Results:
      - Observer tables: results/observer-tables.md
      - Noise study: results/noise-study.md
      - Tuning: results/tuning.md
      - The px4-sih profile: results/px4-sih.md
      - Benchmarks: results/benchmarks.md
  - Changelog: changelog.md
