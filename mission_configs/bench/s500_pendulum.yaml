# Trifilar pendulum of the thesis (section 2.6.1, Table 2.1): the S500 (1.354 kg) on a 0.0908 kg
# disc, one axis at a time; a 0.2408 kg reference body of known inertia 0.0052 kg m^2.
# The thesis times 10 oscillations, three times per axis, and prints only the mean period; it
# does not print the disc radius r or the wire length L, so the geometry constant
# k = r^2 / (4 pi^2 L) is calibrated on the reference body (the reference-disc correction).
# `offboard identify pendulum mission_configs/bench/s500_pendulum.yaml`
schema: offboard.bench.pendulum/1
source: "thesis Table 2.1 (means of 3 x 10 oscillations as printed)"
period_resolution_s: 0.001     # periods printed to the millisecond
mass_resolution_kg: 0.0001
radius_m: null                 # not published
wire_length_m: null            # not published
disc: {mass_kg: 0.0908, periods_s: [2.68], resolution_s: 0.01}   # printed as 2,68
reference: {mass_kg: 0.2408, periods_s: [2.708], inertia_kg_m2: 0.0052,
            inertia_u_kg_m2: 0.000029}   # printed 0.0052: +-0.00005 rounding, /sqrt(3)
axes:
  x: {mass_kg: 1.354, periods_s: [1.856]}
  y: {mass_kg: 1.354, periods_s: [1.85], resolution_s: 0.01}     # printed as 1,85
  z: {mass_kg: 1.354, periods_s: [2.452]}
