"""The operator's cell runner (``scripts/run_cell.sh``): what ros2 launch would have done, for this cell.

Not a node: it validates the configuration (core.cell_config), starts the
simulator or uses the hardware ports, starts the nodes as processes, listens
to the run (monitor.CellMonitor) and ends it. ``python -m calib_rig.cell``.
"""
