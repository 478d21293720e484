"""The training script, kept for ``python -m train.train CONFIG`` in a clone: it lives in the
package as :mod:`diffsim_env.train` (``diffsim train CONFIG`` from anywhere)."""

import sys

from diffsim_env.train import (  # noqa: F401
    ALGOS,
    EVAL_SEED0,
    build_model,
    build_parser,
    load_config,
    main,
    make_venv,
    schedule,
    train,
)

if __name__ == "__main__":
    from diffsim_env.cli import main as cli_main

    raise SystemExit(cli_main(["train", *sys.argv[1:]]))
