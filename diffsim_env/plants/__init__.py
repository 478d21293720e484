"""Plant commands for ``diffsim active --plant`` (see ``docs/plant.md``): :mod:`.example` is
the one to start a real robot's driver from."""
