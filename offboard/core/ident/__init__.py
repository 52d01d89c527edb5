"""Identification of the vehicle's parameters (thesis section 2.6; docs/design/model.md).

Pure fits, one module per method:

- :mod:`pendulum`: trifilar pendulum inertia (eq. 2.34 with T squared, reference-disc correction);
- :mod:`geometry`: inertia from a cylinder-rod-cylinder model (eq. 2.35-2.36);
- :mod:`motor`: dynamometer table -> PWM(f) (eq. 2.37), f(tau) (eq. 2.38), b and c;
- :mod:`flight`: flight-log regression -> thrust per newton (mass or thrust scale), hover
  thrust and the torque-to-angular-acceleration gains (inertias), with confidence intervals.

File reading, plotting and vehicle-file writing live in the ``offboard.app.cmd_identify`` package.
"""
