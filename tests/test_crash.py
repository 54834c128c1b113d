"""Fault injection: kill -9 at chosen points (inside every save window), full disks, read-only targets and
concurrent runs, on real processes, real MuJoCo and real LeRobot datasets.

Each kill is deterministic: the process is told to stop at a named point (``VT_PAUSE_AT``, see
vtdata.files.pause_point), the test waits until it reports that it is there, then kills it with SIGKILL and
checks that every process of the run (workers, ranks, the multiprocessing resource tracker) is gone within
5 s. A full disk is a small tmpfs filled while the process waits at a point (where mounting is not allowed,
the point fails as a full disk would: ENOSPC); a read-only target is a folder without write permission, the
command run without the capabilities that let root ignore it (setpriv), or a read-only mount.
"""

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from safetensors.torch import load_file

from pipelines.cli import main
from vtdata.collect import CollectConfig, collect, finished_shards, work_dir
from vtdata.files import (EXIT_BUSY, EXIT_IO, OutputBusyError, commit_checkpoint, lock_dir, new_checkpoint_stage,
                          remove_stale_temp_dirs)
from vtdata.labels import AlignmentParams

# `vt collect` with these arguments makes TINY (the partner draws use the collection seed)
TINY = CollectConfig(policy="mixed", pegs=("square", "round"), episodes=4, seed=5, max_steps=10, image_size=16,
                     alignment=AlignmentParams(seed=5))
COLLECT_ARGS = ["--policy", "mixed", "--peg", "square,round", "--episodes", "4", "--seed", "5", "--max-steps", "10",
                "--image-size", "16", "--quiet"]
REPR_ARGS = ["--epochs", "2", "--batch-size", "8", "--image-size", "32", "--z-dim", "16", "--quiet"]
POLICY_ARGS = ["--encoder", "none", "--peg", "square", "--max-steps", "8", "--image-size", "16",
               "--steps-per-update", "16", "--batch-size", "8", "--eval-episodes", "0", "--z-norm-steps", "0",
               "--envs", "2", "--quiet"]
ORPHAN_LIMIT_S = 5.0


# --- processes -------------------------------------------------------------------------------------------
def _process_table() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, state) of every process."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                text = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = text[text.rindex(")") + 2:].split()
            table[int(entry)] = (int(fields[1]), fields[0])
    return table


def _descendants(pid: int) -> set[int]:
    table = _process_table()
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, (parent, _) in table.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pids) -> set[int]:
    """The processes among `pids` that still run (a zombie has ended: nothing may reap it here)."""
    table = _process_table()
    return {p for p in pids if p in table and table[p][1] != "Z"}


class Run:
    """A `vt` command in its own process, stopped at the pause points `points` (VT_PAUSE_AT)."""

    def __init__(self, args: list[str], tmp: Path, points: str = "", env: dict | None = None,
                 preexec: list[str] | None = None):
        tag = uuid.uuid4().hex[:6]
        self.report = tmp / f"pause-{tag}.txt"
        self.stdout, self.stderr = tmp / f"out-{tag}.txt", tmp / f"err-{tag}.txt"
        env = {**os.environ, **(env or {}), "VT_PAUSE_AT": points, "VT_PAUSE_FILE": str(self.report)}
        with open(self.stdout, "w") as out, open(self.stderr, "w") as err:
            self.proc = subprocess.Popen([*(preexec or []), sys.executable, "-m", "pipelines.cli", *args], env=env,
                                         stdout=out, stderr=err)

    def wait_paused(self, count: int = 1, timeout: float = 900.0) -> list[str]:
        """Wait (for the event, not a time) until `count` processes of the run stopped at a point."""
        deadline = time.monotonic() + timeout
        while True:
            lines = self.report.read_text().splitlines() if self.report.exists() else []
            if len(lines) >= count:
                return lines
            if self.proc.poll() is not None:
                pytest.fail(f"the run ended (status {self.proc.returncode}) before its pause point:\n"
                            f"{self.stderr.read_text()[-3000:]}")
            assert time.monotonic() < deadline, "safety limit: the run never reached its pause point"
            time.sleep(0.05)

    def go(self, how: str = "") -> None:
        """Let the stopped processes go on ("enospc": fail at the point as a full disk would)."""
        Path(f"{self.report}.go").write_text(how)

    def kill(self) -> float:
        """SIGKILL the main process; returns the seconds until every process of the run had ended."""
        tree = _descendants(self.proc.pid)
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        killed = time.monotonic()
        while _alive(tree) and time.monotonic() - killed < 30:
            time.sleep(0.02)
        seconds = time.monotonic() - killed
        assert not _alive(tree), f"processes of the killed run still alive after {seconds:.0f} s: {_alive(tree)}"
        return seconds

    def finish(self, timeout: float = 900.0) -> tuple[int, str]:
        return self.proc.wait(timeout=timeout), self.stderr.read_text()


def _one_line(stderr: str) -> str:
    lines = [x for x in stderr.splitlines() if x.strip()]
    assert len(lines) == 1, f"expected one line, got {len(lines)}:\n{stderr[-3000:]}"
    return lines[0]


# --- datasets ------------------------------------------------------------------------------------------------
def _tables(root: Path):
    return [pq.read_table(f) for f in sorted((Path(root) / "data").rglob("*.parquet"))]


def _same_dataset(a: Path, b: Path) -> None:
    for x, y in zip(_tables(a), _tables(b), strict=True):
        assert x.equals(y)
    ea, eb = (pq.read_table(Path(r) / "meta" / "episodes" / "chunk-000" / "file-000.parquet") for r in (a, b))
    assert ea.equals(eb)
    assert (a / "meta" / "stats.json").read_text() == (b / "meta" / "stats.json").read_text()
    assert sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file()) == \
        sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())


def _loads(root: Path) -> int:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("vt/crash", root=root, video_backend="pyav")
    ds[len(ds) - 1]
    return ds.num_episodes


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return tmp_path_factory.mktemp("crash")


@pytest.fixture(scope="module")
def reference(base):
    """TINY collected without interruption, as `vt collect` makes it."""
    out = base / "reference"
    assert main(["collect", *COLLECT_ARGS, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def straight_repr(base, reference):
    """Two epochs of train-repr on the reference without interruption."""
    out = base / "repr-straight"
    assert main(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS]) == 0
    return out


def _weights_close(a: Path, b: Path, **tol) -> None:
    wa, wb = load_file(a / "model.safetensors"), load_file(b / "model.safetensors")
    assert wa.keys() == wb.keys()
    for k in wa:
        torch.testing.assert_close(wb[k], wa[k], msg=k, **tol)


# --- a full disk, a read-only folder ---------------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A 64 MB tmpfs (None where mounting is not allowed: the tests then inject ENOSPC at the same point)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        yield None
        return
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _fill(disk: Path) -> Path:
    """Fill the file system of `disk` until a write fails with ENOSPC; returns the ballast file."""
    ballast = disk / "ballast"
    fd = os.open(ballast, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        for size in (1 << 20, 4096, 1):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)
    return ballast


def _set_tree_mode(folder: Path, writable: bool) -> None:
    for path in [folder, *folder.rglob("*")]:
        if path.is_symlink():
            continue
        if path.is_dir():
            path.chmod(0o755 if writable else 0o555)
        else:
            path.chmod(0o644 if writable else 0o444)


def _read_only_runner(folder: Path) -> list[str] | None:
    """Make the tree `folder` read-only for a command: its permission bits, and, as root (who ignores them),
    the command run without the capabilities that override them (setpriv). None where that cannot be had."""
    if os.geteuid() == 0 and shutil.which("setpriv") is None:
        return None
    _set_tree_mode(folder, writable=False)
    return [] if os.geteuid() != 0 else ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner"]


# --- collection ---------------------------------------------------------------------------------------------
def test_collect_killed_with_two_workers_leaves_no_process_and_resumes_to_the_same_dataset(reference, tmp_path):
    out = tmp_path / "killed"
    run = Run(["collect", *COLLECT_ARGS, "--workers", "2", "--publish-every", "0", "--out", str(out)], tmp_path,
              points="collect.shard-written#2")
    run.wait_paused(2)  # each worker wrote two shards and stopped; the main process published what it got
    # a second writer on the same output refuses, naming the first; it never crashes
    with pytest.raises(OutputBusyError, match=f"pid {run.proc.pid}"):
        collect(TINY, out, resume=True)
    seconds = run.kill()
    assert seconds < ORPHAN_LIMIT_S
    print(f"every process of the killed collection ended {seconds:.2f} s after its main process")
    assert len(finished_shards(work_dir(out))) == 4
    if out.exists():  # what was published loads
        assert 1 <= _loads(out) <= 4
    # right away (no worker of the killed run writes any more): the resume completes it
    assert main(["collect", *COLLECT_ARGS, "--out", str(out), "--resume"]) == 0
    _same_dataset(reference, out)
    assert not work_dir(out).exists()


def _pids(lines: list[str]) -> list[int]:
    return [int(line.split()[1]) for line in lines]


def test_a_collection_worker_that_dies_is_replaced_and_the_dataset_is_the_same(reference, tmp_path):
    """A worker that a native crash ends (SIGABRT, as glibc's heap check sends it) while it collects: new
    workers redo its episodes, the collection ends with status 0 and the same dataset, stderr names the
    restart and faulthandler's stack of the dead worker."""
    out = tmp_path / "crashed"
    run = Run(["collect", *COLLECT_ARGS, "--workers", "2", "--publish-every", "0", "--out", str(out)], tmp_path,
              points="collect.writing-shard#1")
    first = _pids(run.wait_paused(2))  # both workers simulated an episode and are about to write it
    os.kill(first[0], signal.SIGABRT)
    replaced = _pids(run.wait_paused(4))[2:]  # the new pool's two workers, at the same point
    assert not set(replaced) & set(first)
    run.go()
    status, stderr = run.finish()
    assert status == 0, stderr
    assert "a collection worker died" in stderr and "restart 1 of 2" in stderr, stderr
    assert "Fatal Python error: Aborted" in stderr and "pause_point" in stderr, stderr  # where it died
    _same_dataset(reference, out)
    assert not work_dir(out).exists()


def test_a_collection_whose_workers_keep_dying_stops_with_one_error(tmp_path):
    """The third death in one collection ends it (exit 1) with an error that says so and how to go on."""
    out = tmp_path / "crashing"
    run = Run(["collect", *COLLECT_ARGS, "--workers", "2", "--publish-every", "0", "--out", str(out)], tmp_path,
              points="collect.writing-shard#1")
    for round_ in range(1, 4):
        pids = _pids(run.wait_paused(2 * round_))[-2:]
        os.kill(pids[0], signal.SIGKILL)
    status, stderr = run.finish()
    assert status == 1, stderr
    assert stderr.count("starting new workers") == 2, stderr
    assert "died" in stderr and "3 times" in stderr and "--resume" in stderr, stderr
    assert finished_shards(work_dir(out)) == {}


def test_a_resume_waits_for_workers_of_a_killed_run(tmp_path, monkeypatch):
    """Were a worker of a killed run still alive (it holds the workers' lock while it lives), a resume would
    wait for it, then refuse: it never races it."""
    import vtdata.collect as collect_module

    out = tmp_path / "x"
    work = work_dir(out)
    (work / "episodes").mkdir(parents=True)
    (work / "config.json").write_text(json.dumps(TINY.to_dict()))
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time\n"
                               f"fd = os.open({str(work / collect_module.WORKERS_LOCK_FILE)!r}, os.O_RDWR | os.O_CREAT)\n"
                               "fcntl.flock(fd, fcntl.LOCK_SH); print('held', flush=True); time.sleep(120)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(collect_module, "WORKERS_WAIT_S", 0.5)
        with pytest.raises(OutputBusyError, match="worker processes of an earlier run"):
            collect(TINY, out, resume=True)
    finally:
        holder.kill()
        holder.wait()
    assert not finished_shards(work)


def test_full_disk_during_collection_gives_one_line_and_keeps_what_was_published(reference, tmp_path,
                                                                                  small_disk):
    root = small_disk or tmp_path
    out = root / "ds"
    run = Run(["collect", *COLLECT_ARGS, "--publish-every", "0", "--out", str(out)], tmp_path,
              points="collect.writing-shard#2")
    run.wait_paused()  # episode 0 is published; episode 1 is about to be written
    ballast = _fill(small_disk) if small_disk else None
    run.go("" if small_disk else "enospc")
    status, stderr = run.finish()
    line = _one_line(stderr)
    print(line)
    assert status == EXIT_IO, stderr
    assert "no space left on device" in line and "--resume" in line, line
    assert _loads(out) == 1  # published before the disk filled: still loadable
    if ballast is not None:
        ballast.unlink()
    collect(TINY, out, resume=True)
    _same_dataset(reference, out)


def test_read_only_target_gives_one_line_and_creates_nothing(tmp_path):
    parent = tmp_path / "read-only"
    parent.mkdir()
    runner = _read_only_runner(parent)
    if runner is None:
        pytest.skip("running as root without setpriv: cannot make a folder read-only for a command")
    try:
        run = Run(["collect", *COLLECT_ARGS, "--out", str(parent / "ds")], tmp_path, preexec=runner)
        status, stderr = run.finish()
    finally:
        _set_tree_mode(parent, writable=True)
    line = _one_line(stderr)
    print(line)
    assert status == EXIT_IO, stderr
    assert "permission denied" in line or "read-only" in line, line
    assert list(parent.iterdir()) == []


def test_bad_values_and_a_file_as_out_leave_nothing(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["collect", *COLLECT_ARGS, "--image-size", "8", "--out", str(out)]) == 2
    assert "image_size" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # neither x nor .x.vt-work: the corrected command just runs
    plain = tmp_path / "file"
    plain.write_text("not a dataset")
    assert main(["collect", *COLLECT_ARGS, "--out", str(plain)]) == 2
    err = capsys.readouterr().err
    assert "is a file, not a dataset folder" in err and "finished dataset" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


# --- merge and push ---------------------------------------------------------------------------------------------
def test_merge_killed_before_its_swap_leaves_nothing_that_the_next_merge_keeps(reference, tmp_path):
    straight = tmp_path / "straight"
    assert main(["merge", str(reference), str(reference), "--out", str(straight), "--quiet"]) == 0
    out = tmp_path / "merged"
    run = Run(["merge", str(reference), str(reference), "--out", str(out), "--quiet"], tmp_path, points="merge.built")
    run.wait_paused()
    assert run.kill() < ORPHAN_LIMIT_S
    assert not out.exists() and list(tmp_path.glob(".merged.tmp-*"))  # the built copy a killed merge left
    assert main(["merge", str(reference), str(reference), "--out", str(out), "--quiet"]) == 0
    assert not list(tmp_path.glob(".merged.tmp-*"))
    _same_dataset(straight, out)


def test_push_killed_while_copying_and_before_its_manifest(reference, tmp_path, monkeypatch):
    from vtdata.store import LocalStore, content_hash

    home = tmp_path / "home"
    env = {"VT_HOME": str(home)}
    monkeypatch.setenv("VT_HOME", str(home))
    folder = home / "datasets" / "tiny"
    for point in ("store.copied", "store.before-manifest"):
        run = Run(["push", str(reference), "tiny@v1", "--quiet"], tmp_path, points=point, env=env)
        run.wait_paused()
        assert run.kill() < ORPHAN_LIMIT_S
        assert LocalStore().list() == []  # no version: its manifest was not written
        if point == "store.copied":
            assert list(folder.glob(".tmp-v1-*"))  # the copy it left (the next push removes it)
    assert not list(folder.glob(".tmp-*"))
    assert (folder / "v1").is_dir() and not (folder / "v1.json").exists()  # renamed, killed before its manifest
    assert main(["push", str(reference), "tiny@v1", "--quiet"]) == 0
    assert not list(folder.glob(".tmp-*"))
    manifest = LocalStore().manifest("tiny", "v1")
    assert manifest["content_hash"] == content_hash(reference) == content_hash(folder / "v1")
    assert stat.S_IMODE((folder / "v1.json").stat().st_mode) == 0o444  # read-only like the data it describes


def test_a_temporary_folder_in_use_is_never_removed(tmp_path):
    live, stale = tmp_path / ".ds.tmp-live", tmp_path / ".ds.tmp-stale"
    live.mkdir()
    stale.mkdir()
    (stale / "f").write_text("left by a killed run")
    in_use = lock_dir(live)
    assert remove_stale_temp_dirs(tmp_path, ".ds.tmp-*") == [stale]
    assert live.is_dir()
    in_use.release()
    assert remove_stale_temp_dirs(tmp_path, ".ds.tmp-*") == [live]


# --- checkpoints --------------------------------------------------------------------------------------------------
COMMIT_SCRIPT = """
import sys
from pathlib import Path
from vtdata.files import commit_checkpoint, new_checkpoint_stage
out, version, names = Path(sys.argv[1]), sys.argv[2], sys.argv[3].split(",")
stage = new_checkpoint_stage(out)
for name in names:
    (stage / name).write_text(version + " " + name)
commit_checkpoint(out, stage, names)
"""


def _versions(out: Path, names) -> set[str]:
    return {(out / n).read_text().split()[0] if (out / n).is_file() else "absent" for n in names}


@pytest.mark.parametrize("point", ["checkpoint.staged", "checkpoint.committed"])
@pytest.mark.parametrize("before", ["none", "legacy", "committed"])
def test_a_checkpoint_killed_while_committing_reads_whole(tmp_path, point, before):
    """Killed at either side of the commit, a checkpoint folder reads as the previous checkpoint or the new one,
    never a mix: the first one, one over plain files (written by an earlier vt, copied or pulled), one over a
    committed one. The next commit clears what the killed one left."""
    out = tmp_path / "ckpt"
    out.mkdir()
    names = ["model.safetensors", "optimizer.pt", "checkpoint.json"]
    if before == "legacy":
        for n in names:
            (out / n).write_text(f"v1 {n}")
    elif before == "committed":
        stage = new_checkpoint_stage(out)
        for n in names:
            (stage / n).write_text(f"v1 {n}")
        commit_checkpoint(out, stage, names)
    old = {"none": {"absent"}, "legacy": {"v1"}, "committed": {"v1"}}[before]
    report = tmp_path / "pause.txt"
    proc = subprocess.Popen([sys.executable, "-c", COMMIT_SCRIPT, str(out), "v2", ",".join(names)],
                            env={**os.environ, "VT_PAUSE_AT": point, "VT_PAUSE_FILE": str(report)})
    while not report.exists():
        assert proc.poll() is None
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    assert _versions(out, names) == (old if point == "checkpoint.staged" else {"v2"})
    stage = new_checkpoint_stage(out)
    for n in names:
        (stage / n).write_text(f"v3 {n}")
    commit_checkpoint(out, stage, names)
    assert _versions(out, names) == {"v3"}
    assert sorted(p.name for p in (out / ".checkpoint").iterdir()) == ["current", stage.name]


def test_train_repr_killed_in_its_save_window_resumes_to_the_straight_run(reference, straight_repr, tmp_path):
    """The window that ended a run: the epoch's files written, the commit not yet made. With two data-parallel
    ranks, whose first one stops there."""
    from vtmodels.train import TrainConfig, load_checkpoint, read_metadata, train

    out = tmp_path / "repr"
    run = Run(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS, "--nproc", "2"], tmp_path,
              points="checkpoint.staged#2")
    run.wait_paused()
    with pytest.raises(OutputBusyError, match="another process"):  # a second trainer refuses
        train(reference, out, TrainConfig.from_dict(read_metadata(out)["train_config"]), resume=True,
              progress=False)
    seconds = run.kill()
    assert seconds < ORPHAN_LIMIT_S
    print(f"both ranks ended {seconds:.2f} s after the killed main process")
    _, meta = load_checkpoint(out)  # the last committed checkpoint is whole and usable
    assert meta["epoch"] == 1
    assert main(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS]) == 2  # holds one
    assert main(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS, "--resume"]) == 0
    assert read_metadata(out)["epoch"] == 2
    # epoch 1 ran on two ranks: equal up to float summation order (as vt train-repr --nproc is tested)
    _weights_close(straight_repr, out, atol=2e-5, rtol=1e-4)
    lines = [json.loads(x)["epoch"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert lines == [1, 2]
    assert sorted(p.name for p in (out / ".checkpoint").iterdir())[0] == "current"
    assert len(list((out / ".checkpoint").iterdir())) == 2  # the pointer and one checkpoint


def test_full_disk_at_a_checkpoint_gives_one_line_and_keeps_the_last_one(reference, straight_repr, tmp_path,
                                                                         small_disk):
    from vtmodels.train import load_checkpoint

    out = (small_disk or tmp_path) / "repr"
    run = Run(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS], tmp_path,
              points="checkpoint.stage#2")
    run.wait_paused()  # epoch 2 trained, about to be saved
    ballast = _fill(small_disk) if small_disk else None
    run.go("" if small_disk else "enospc")
    status, stderr = run.finish()
    line = _one_line(stderr)
    print(line)
    assert status == EXIT_IO and "no space left on device" in line and "--resume" in line, stderr
    assert load_checkpoint(out)[1]["epoch"] == 1
    if ballast is not None:
        ballast.unlink()
    assert main(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS, "--resume"]) == 0
    _weights_close(straight_repr, out, atol=1e-6, rtol=0)


def test_read_only_checkpoint_folder_gives_one_line_and_stays_as_it_was(reference, straight_repr, tmp_path):
    from vtdata.store import content_hash

    out = tmp_path / "repr"
    shutil.copytree(straight_repr, out, symlinks=True)
    before = content_hash(out)
    runner = _read_only_runner(out)
    if runner is None:
        pytest.skip("running as root without setpriv: cannot make a folder read-only for a command")
    try:
        run = Run(["train-repr", "--dataset", str(reference), "--out", str(out), *REPR_ARGS[2:], "--epochs", "3",
                   "--resume"], tmp_path, preexec=runner)
        status, stderr = run.finish()
    finally:
        _set_tree_mode(out, writable=True)
    line = _one_line(stderr)
    print(line)
    assert status == EXIT_IO and ("permission denied" in line or "read-only" in line), stderr
    assert content_hash(out) == before


# --- policies ---------------------------------------------------------------------------------------------------
def test_train_policy_killed_in_its_save_window_resumes_from_its_last_checkpoint(tmp_path):
    """Killed while update 2 is being saved, the policy folder holds update 1, whole; resumed, it trains on as a
    run stopped cleanly after update 1 and resumed does (a resume drops the episodes running at the stop)."""
    from vtrl.policy import load_policy, read_policy_metadata

    killed, stopped = tmp_path / "killed", tmp_path / "stopped"
    run = Run(["train-policy", *POLICY_ARGS, "--episodes", "4", "--out", str(killed)], tmp_path,
              points="checkpoint.staged#2")
    run.wait_paused()
    seconds = run.kill()
    assert seconds < ORPHAN_LIMIT_S
    print(f"both env workers ended {seconds:.2f} s after the killed trainer")
    assert read_policy_metadata(killed)["progress"]["updates"] == 1
    load_policy(killed)  # whole: every file matches checkpoint.json
    assert main(["train-policy", *POLICY_ARGS, "--episodes", "2", "--out", str(stopped), "--vec-env", "dummy"]) == 0
    assert read_policy_metadata(stopped)["progress"]["updates"] == 1
    for folder in (killed, stopped):
        assert main(["train-policy", *POLICY_ARGS, "--episodes", "4", "--out", str(folder), "--vec-env", "dummy",
                     "--resume"]) == 0
    progress = [{k: v for k, v in read_policy_metadata(f)["progress"].items() if k != "seconds"}  # wall time
                for f in (killed, stopped)]
    assert progress[0] == progress[1] and progress[0]["sessions"] == 2
    assert (killed / "model.safetensors").read_bytes() == (stopped / "model.safetensors").read_bytes()
    assert (killed / "episodes.jsonl").read_text() == (stopped / "episodes.jsonl").read_text()
    assert np.isfinite(read_policy_metadata(killed)["metrics"]["recent_reward_percent"])
