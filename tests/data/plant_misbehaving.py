"""Plant commands that misbehave, for tests/test_robot.py.

    python plant_misbehaving.py EXPERIMENT.yaml --hang PIDS      # start a child, hang
    python plant_misbehaving.py EXPERIMENT.yaml --hang PIDS --ignore-term
    python plant_misbehaving.py EXPERIMENT.yaml --leave-child PIDS  # log, exit, child left

PIDS receives the plant's pid and its child's, one a line, written whole (renamed into place)
once both run: the test waits for that file, then acts.
"""

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("experiment")
ap.add_argument("--hang", type=Path)
ap.add_argument("--leave-child", type=Path)
ap.add_argument("--ignore-term", action="store_true")
args = ap.parse_args()
if args.ignore_term:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
pids = args.hang or args.leave_child
# A child that inherits stdout and stderr (a robot driver's helper, a logger).
ignore = "signal.signal(signal.SIGTERM, signal.SIG_IGN)" if args.ignore_term else "pass"
child = subprocess.Popen([sys.executable, "-c", f"import signal, time\n{ignore}\ntime.sleep(1e5)"])
tmp = pids.with_suffix(".tmp")
tmp.write_text(f"{os.getpid()}\n{child.pid}\n")
os.replace(tmp, pids)
if args.hang:
    while True:
        time.sleep(1000)
from diffsim_env.active import SimulatedPlant  # noqa: E402

exp = Path(args.experiment)
log = exp.with_name(exp.stem + "_robot.csv")
SimulatedPlant(Path(__file__).with_name("active_plant.yaml"))(exp, log, 1)
print(log)
