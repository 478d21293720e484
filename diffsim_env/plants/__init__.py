"""Plant commands for ``diffsim active --plant`` (see ``docs/plant.md``): :mod:`.example` is
the one to start a real robot's driver from (read the sensors, ``Onboard.step``, send the
command, log, stop the motors on SIGTERM); :mod:`.standin` is the stand-in robot it drives,
written apart from diffsim's model, whose structure can differ from it."""
