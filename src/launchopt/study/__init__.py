"""What-if studies: sweeps over named parameters, firing tables and aiming.

- :mod:`.grid`: the cases of a sweep and their continuation paths;
- :mod:`.paths`: solving one path (the code a worker runs);
- :mod:`.runner`: back ends (this process, a local pool, Dask) and the sweep driver;
- :mod:`.store`: the SQLite results store;
- :mod:`.table`: firing tables and ``aim``;
- :mod:`.plots`: pictures of a study.
"""

from .grid import Axis, Grid, parse_axis
from .runner import SweepResult, WorkerDied, run_sweep
from .store import Store, read_store

__all__ = ["Axis", "Grid", "parse_axis", "run_sweep", "SweepResult", "WorkerDied", "Store", "read_store"]
