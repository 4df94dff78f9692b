"""Drive adapters: how wheel set-points reach a chair's motor drives and how their feedback
comes back, in the style of a ros2_control hardware interface.

The control law and the node's lifecycle do not know which drive is on the bus. An adapter
(:class:`afc_embedded.drives.base.DriveAdapter`) turns the node's per-tick wheel command into
the drive's own frames, turns the drive's feedback into cumulative wheel counts for the
odometry, and reports the drive's health (heartbeat, faults, enable state).

- ``afc``: this project's DBC (``MotorCommand`` / ``WheelEncoders``), the default.
- ``odrive``: ODrive-style drives speaking CANSimple (``dbc/odrive-cansimple.dbc``).
- ``cia402``: CANopen drives with the CiA 402 drive profile (the ``canopen`` package).
"""

from __future__ import annotations

DRIVE_KINDS = ("afc", "odrive", "cia402")
