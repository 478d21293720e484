"""Issue 26: a real robot in the loop. A plant command is stopped with its whole process group
on every way diffsim stops (Ctrl-C, SIGTERM, the time-out), and a round ends when the command
exits, whatever its children hold. Signals go to a real ``diffsim active`` subprocess once the
plant has written its pids (the test waits for that file, never for a delay)."""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from diffsim_env.active import ActiveError, PlantError, active_tune

DATA = Path(__file__).parent / "data"
MODEL = DATA / "active_model.yaml"
MISBEHAVING = f"{sys.executable} {DATA / 'plant_misbehaving.py'}"
SMALL = ["--candidates", "3", "--realizations", "4", "--trials", "4", "--budget", "1"]
SMALL_KW = dict(
    candidates=3, realizations=4, trials=4, posterior_draws=3, predict_seeds=2, true_seeds=20
)


def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def running(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            stat = f.read()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] not in "ZX"


def wait_for_pids(path: Path, proc: subprocess.Popen, deadline: float = 600.0) -> list[int]:
    """The pids the plant wrote (the file appears whole), polled while ``proc`` runs; the
    deadline is generous: it only turns a broken run into a failure instead of a hang."""
    end = time.monotonic() + deadline
    while not path.exists():
        if proc.poll() is not None:
            pytest.fail(f"diffsim exited ({proc.returncode}) first: {proc.stderr.read()}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail("the plant never started")
        time.sleep(0.05)
    return [int(x) for x in path.read_text().split()]


def _sigint_ignored() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def start(
    tmp_path: Path, plant: str, *extra: str, preexec: Any = _sigint_default
) -> subprocess.Popen:
    """``diffsim active`` in a subprocess whose SIGINT is the default whatever this test run
    inherited (a run in the background or under ``nohup`` starts with SIGINT ignored)."""
    cmd = [sys.executable, "-m", "diffsim_env", "active", "--plant", plant, "--problem"]
    return subprocess.Popen(
        [*cmd, str(MODEL), *SMALL, "--output", str(tmp_path / "out"), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=preexec,
    )


@pytest.fixture
def sigint_raises() -> Iterator[None]:
    """Ctrl-C raises ``KeyboardInterrupt`` in this process for the test, whatever the test
    run inherited: started in the background or under ``nohup``, SIGINT is ignored and Python
    installs no handler for it, so a signal the test sends itself would be lost (and a stop
    would wait out its whole grace)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize(
    ("sig", "status", "word", "preexec"),
    [
        (signal.SIGINT, 130, "interrupted", _sigint_default),
        (signal.SIGTERM, 143, "terminated by SIGTERM", _sigint_default),
        # Started ignoring SIGINT (a background job of a script): SIGTERM still stops it.
        (signal.SIGTERM, 143, "terminated by SIGTERM", _sigint_ignored),
    ],
)
def test_a_signal_to_diffsim_stops_the_plant_group_first(tmp_path, sig, status, word, preexec):
    pids_file = tmp_path / "pids"
    p = start(tmp_path, f"{MISBEHAVING} --hang {pids_file}", preexec=preexec)
    pids = wait_for_pids(pids_file, p)
    assert all(running(x) for x in pids)
    p.send_signal(sig)
    _, err = p.communicate(timeout=600)
    lines = [x for x in err.splitlines() if x.strip()]
    assert p.returncode == status, err
    assert len(lines) == 1 and lines[0].startswith(f"diffsim active: {word} (round 1: "), err
    assert f"stopped the plant command's process group {pids[0]} (SIGTERM)" in lines[0]
    # diffsim waited for the whole group: neither the plant nor its child runs.
    assert not any(running(x) for x in pids), pids
    # The finished round 0 stays.
    assert (tmp_path / "out" / "tuned.yaml").is_file()


def test_a_plant_that_ignores_sigterm_is_killed(tmp_path):
    pids_file = tmp_path / "pids"
    p = start(tmp_path, f"{MISBEHAVING} --hang {pids_file} --ignore-term")
    pids = wait_for_pids(pids_file, p)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=600)
    assert p.returncode == 130, err
    assert "(SIGTERM, then SIGKILL after 5 s)" in err, err
    assert not any(running(x) for x in pids), pids


def _sh_plant(script: str) -> str:
    """A plant command that is a shell script (``$1``: the experiment): it starts in
    milliseconds, so a short time-out is not spent before it has started its child."""
    return f"sh -c {shlex.quote(script)} plant"


def test_a_time_out_stops_the_plant_group(tmp_path):
    # The plant writes its pids (its own, its child's) and hangs. A time-out that fires before
    # the pids are written is retried with a longer one (bounded tries, no assumption about
    # how fast a loaded machine starts a process).
    pids_file = tmp_path / "pids"
    hang = f"sleep 100000 & echo $$ $! > {pids_file}.tmp && mv {pids_file}.tmp {pids_file}; wait"
    for timeout in ("1", "8", "60"):
        p = start(tmp_path, _sh_plant(hang), "--plant-timeout", timeout, "--overwrite")
        _, err = p.communicate(timeout=600)
        if pids_file.exists():
            break
    pids = [int(x) for x in pids_file.read_text().split()]
    lines = [x for x in err.splitlines() if x.strip()]
    assert p.returncode == 2 and len(lines) == 1, err
    assert f"round 1: the plant command took longer than {timeout} s (--plant-timeout)" in lines[0]
    assert f"stopped the plant command's process group {pids[0]}" in lines[0]
    assert not any(running(x) for x in pids), pids


@pytest.fixture
def left_child(tmp_path):
    """A process group whose leader started a child that ignores SIGTERM, wrote both pids and
    exited: ``(proc, pids)`` once the leader has exited (the child runs). The group is killed
    at the end whatever the test did, so that a failing test leaks nothing."""
    pids_file = tmp_path / "pids"
    script = (
        f"trap '' TERM; sleep 100000 & echo $$ $! > {pids_file}.tmp && "
        f"mv {pids_file}.tmp {pids_file}"
    )
    proc = subprocess.Popen(["sh", "-c", script], start_new_session=True)
    proc.wait(timeout=600)
    yield proc, [int(x) for x in pids_file.read_text().split()]
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


class _SignalAtFirstPause:
    """A stand-in for the plant module's ``time``: its first ``sleep`` (the stop's first wait
    for the group, in the grace before SIGKILL) sends ``signals`` to this process, as a user
    pressing Ctrl-C again would, so that no timing is assumed."""

    def __init__(self, *signals: int):
        self.signals = list(signals)
        self.monotonic = time.monotonic

    def sleep(self, seconds: float) -> None:
        while self.signals:
            os.kill(os.getpid(), self.signals.pop(0))
        time.sleep(seconds)


def test_a_signal_while_a_left_child_is_stopped_kills_the_group_and_says_so(
    left_child, monkeypatch, sigint_raises
):
    # The plant exited and left a child that ignores SIGTERM: diffsim is in the grace before
    # SIGKILL (600 s here) when a second and a third signal come. Neither interrupts the stop:
    # the group gets SIGKILL at once, the wait goes on until none of it runs, and then the
    # first signal is raised again, carrying what was stopped.
    import diffsim_env.plant as plant_mod

    proc, pids = left_child
    assert running(pids[1])
    monkeypatch.setattr(plant_mod, "time", _SignalAtFirstPause(signal.SIGINT, signal.SIGINT))
    with pytest.raises(KeyboardInterrupt) as e:
        plant_mod.stop_group(proc, grace=600, label="round 2")
    assert e.value.__notes__ == [
        f"round 2: stopped the plant command's process group {pids[0]} "
        "(SIGTERM, then SIGKILL at once on a signal)"
    ]
    assert not running(pids[1])
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_a_second_signal_on_the_way_out_only_cuts_the_grace_short(
    left_child, monkeypatch, sigint_raises
):
    # diffsim is already leaving with an exception of its own (the first signal): the second
    # one hurries the stop and is not raised over the first.
    import diffsim_env.plant as plant_mod

    proc, pids = left_child
    monkeypatch.setattr(plant_mod, "time", _SignalAtFirstPause(signal.SIGINT))
    note = plant_mod.stop_group(proc, grace=600, resignal=False)
    assert note == (
        f"stopped the plant command's process group {pids[0]} "
        "(SIGTERM, then SIGKILL at once on a signal)"
    )
    assert not running(pids[1])


@pytest.mark.parametrize(
    ("end", "message"),
    [
        ("exit 3", "round 1: the plant command exited with status 3: "),
        ('echo "$(dirname "$1")"', "round 1: the plant's log "),  # a directory, not a log
    ],
)
def test_a_failing_plant_that_leaves_a_child_says_it_was_stopped(tmp_path, end, message):
    pids_file = tmp_path / "pids"
    script = f"sleep 100000 & echo $$ $! > {pids_file}.tmp && mv {pids_file}.tmp {pids_file}; {end}"
    with pytest.raises(PlantError) as e:
        active_tune(_sh_plant(script), MODEL, budget=1, output=None, pdf=False, **SMALL_KW)
    pids = [int(x) for x in pids_file.read_text().split()]
    assert str(e.value).startswith(message), e.value
    assert f"; stopped the plant command's process group {pids[0]} (SIGTERM)" in str(e.value)
    assert not any(running(x) for x in pids), pids


def test_a_callable_plant_returning_a_broken_path_like_is_a_plant_error(tmp_path):
    class Broken:
        def __fspath__(self):
            return b"/tmp/log.csv"  # bytes: not a path pathlib takes

    with pytest.raises(PlantError, match=r"^round 1: the plant returned a path-like Broken "):
        active_tune(lambda _: Broken(), MODEL, budget=1, output=None, pdf=False, **SMALL_KW)


def test_a_plant_command_that_cannot_be_split_is_named(tmp_path):
    with pytest.raises(ActiveError, match=r"^plant: cannot split the command .*No closing quot"):
        active_tune("python -m 'x", MODEL, budget=1, output=tmp_path / "out", pdf=False)
    assert not (tmp_path / "out").exists()


def test_the_plant_command_gets_an_absolute_experiment_path(tmp_path, monkeypatch):
    # A driver that changes directory first still finds its experiment (the loop's output
    # directory given relative).
    from diffsim_env.plant import CommandPlant

    driver = tmp_path / "driver.sh"
    driver.write_text('#!/bin/sh\ncd / || exit 9\ntest -f "$1" || exit 5\necho "$1"\n')
    driver.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    Path("out").mkdir()
    Path("out/round_1.yaml").write_text("x: 1\n")
    got = CommandPlant(str(driver))(Path("out/round_1.yaml"), Path("out/round_1.csv"), 1)
    assert got == tmp_path / "out" / "round_1.yaml"


def test_the_round_ends_when_the_plant_exits_whatever_its_children_hold(tmp_path):
    # The plant writes its log and exits, leaving a child that holds its stdout and stderr.
    # The round used to wait for those pipes to close: the time-out (300 s here) and a
    # PlantError. Now it ends at the exit, and the child left behind is stopped.
    pids_file = tmp_path / "pids"
    s = active_tune(
        f"{MISBEHAVING} --leave-child {pids_file}",
        MODEL,
        budget=1,
        output=tmp_path / "out",
        pdf=False,
        plant_timeout=300,
        **SMALL_KW,
    )
    assert [r["round"] for r in s["rounds"]] == [0, 1]
    pids = [int(x) for x in pids_file.read_text().split()]
    assert not any(running(x) for x in pids), pids
    (note,) = s["plant_notes"]
    assert note.startswith("round 1: the plant command exited leaving processes running; ")
    assert f"process group {pids[0]} (SIGTERM" in note


def test_the_example_plant_drives_an_experiment(tmp_path):
    exp = tmp_path / "round_1.yaml"
    exp.write_text((MODEL).read_text())
    r = subprocess.run(
        [sys.executable, "-m", "diffsim_env.plants.example", str(exp)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    log = Path(r.stdout.strip().splitlines()[-1])
    from diffsim_env.identify import experiment_array, read_log

    assert experiment_array(read_log(log), 0.01).shape == (501, 7)


def test_the_example_plant_stops_on_sigterm(tmp_path):
    exp = tmp_path / "round_1.yaml"
    d = MODEL.read_text().replace("sim_time: 5.0", "sim_time: 1000.0")
    exp.write_text(d)
    p = subprocess.Popen(
        [sys.executable, "-m", "diffsim_env.plants.example", str(exp), "--realtime"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    # It ticks at wall-clock speed for 1000 s; it must stop on SIGTERM, motors at zero. Its
    # "driving" line comes after its SIGTERM handler is set.
    assert p.stdout.readline().startswith("driving round_1.yaml"), p.stderr.read()
    os.killpg(p.pid, signal.SIGTERM)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 143 and "stopped by SIGTERM: motors at zero" in err, err


#: ``diffsim active`` whose PDF writer prints READY once its first page is in the file.
PDF_MARKED = """
import sys
from matplotlib.backends import backend_pdf
from diffsim_env.cli import main

save = backend_pdf.PdfPages.savefig

def savefig(self, *a, **k):
    save(self, *a, **k)
    print("READY", flush=True)
    import time
    while True:  # the rest of a long report
        time.sleep(0.01)

backend_pdf.PdfPages.savefig = savefig
raise SystemExit(main(sys.argv[1:]))
"""


def test_ctrl_c_while_the_report_is_written_leaves_no_partial_file(tmp_path):
    out = tmp_path / "out"
    plant = ["--plant", str(DATA / "active_plant.yaml"), "--problem", str(MODEL)]
    p = subprocess.Popen(
        [sys.executable, "-c", PDF_MARKED, "active", *plant, *SMALL, "--output", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_sigint_default,
    )
    for line in p.stdout:
        if line.strip() == "READY":
            p.send_signal(signal.SIGINT)
            break
    _, err = p.communicate(timeout=600)
    assert p.returncode == 130, err
    # The finished rounds stay; the half-written report does not, nor any temporary file.
    assert sorted(x.name for x in out.iterdir()) == [
        "experiments",
        "rounds.csv",
        "summary.json",
        "tuned.yaml",
    ]


def test_a_chatty_plant_is_read_by_its_last_lines(tmp_path):
    # 3 MB of output before the log's path: only the end of the output is read.
    script = tmp_path / "chatty.sh"
    script.write_text(
        "#!/bin/sh\nhead -c 3000000 /dev/zero | tr '\\0' x\necho\n"
        f'exec {sys.executable} {DATA / "plant_command.py"} "$1"\n'
    )
    script.chmod(0o755)
    s = active_tune(str(script), MODEL, budget=1, output=None, pdf=False, **SMALL_KW)
    assert [r["round"] for r in s["rounds"]] == [0, 1]
