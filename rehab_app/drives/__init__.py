"""Servo drives that speak the CiA 402 drive profile over CANopen.

:mod:`~rehab_app.drives.bus` is the CAN bus between processes on this machine (a hub on
the loopback interface speaking socketcand's protocol), :mod:`~rehab_app.drives.cia402`
the drive profile's objects, state machine and units, :mod:`~rehab_app.drives.sim` a
simulated drive per joint serving the project's arm (``rehab-app drive-sim``), and
:mod:`~rehab_app.drives.master` the CANopen master that brings the drives up and runs
their cyclic exchange. Nothing here imports the dashboard.
"""
