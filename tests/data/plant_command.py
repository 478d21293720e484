"""A plant command for tests/test_active.py: drives the experiment it is given on the hidden
robot of active_plant.yaml and prints the path of the log it wrote.

    python plant_command.py EXPERIMENT.yaml [--fail-after N] [--drop-column C] [--sleep S]
"""

import argparse
import sys
import time
from pathlib import Path

from diffsim_env.active import SimulatedPlant

ap = argparse.ArgumentParser()
ap.add_argument("experiment")
ap.add_argument("--fail-after", type=int, default=None, help="fail from the N+1-th call on")
ap.add_argument("--drop-column", default=None)
ap.add_argument("--sleep", type=float, default=0.0)
args = ap.parse_args()
exp = Path(args.experiment)
calls = exp.parent / "plant_calls.txt"
n = int(calls.read_text()) + 1 if calls.exists() else 1
calls.write_text(str(n))
if args.fail_after is not None and n > args.fail_after:
    print("motor driver not responding", file=sys.stderr)
    sys.exit(3)
time.sleep(args.sleep)
plant = SimulatedPlant(Path(__file__).with_name("active_plant.yaml"))
log = exp.with_name(exp.stem + "_robot.csv")
plant(exp, log, n)
if args.drop_column == "all":
    log.write_text(log.read_text().splitlines()[0] + "\n")
elif args.drop_column:
    lines = log.read_text().splitlines()
    names = lines[0].split(",")
    i = names.index(args.drop_column)
    log.write_text(
        "\n".join(",".join(c for j, c in enumerate(x.split(",")) if j != i) for x in lines) + "\n"
    )
print(f"drove {exp.name}")
print(log)
