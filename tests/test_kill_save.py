"""SIGKILL during ``TrajectoryResult.save``: a result file is the old one or the new one, whole;
nothing but complete results and hidden temporaries is ever left; the next save sweeps a dead
writer's temporaries; concurrent savers to one name both survive.

The savers are real processes: a small Python script run with ``sys.executable`` (a "zygote"
that imports fivebar_pin and loads the two versions once) forks one saver per round, which
saves in a loop until the test kills it with SIGKILL after a random delay (seeded), so the
kills land anywhere in a save: while serialising, in the temporary file, between the link and
the unlink, in the fsync of the directory. The zygote reaps each killed saver, so its pid is
really dead (not a zombie) when the next save looks for stale temporaries.
"""

from __future__ import annotations

import errno
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import result as result_module
from fivebar_pin.result import TrajectoryResult

REPO = Path(__file__).resolve().parents[1]
KILLS = 20  # per test
MAX_DELAY_S = 0.25  # a kill lands within the first few saves of a saver

ZYGOTE = r'''
import os, sys, signal
from pathlib import Path
from fivebar_pin.result import TrajectoryResult

versions = [TrajectoryResult.load(p) for p in sys.argv[1:]]
print("ready", flush=True)
for line in sys.stdin:
    cmd, *rest = line.split()
    if cmd == "fork":  # fork MODE TARGET: a saver that saves forever (until killed)
        mode, target = rest
        pid = os.fork()
        if pid == 0:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            if mode.endswith("-nolink"):  # a file system without hard links
                def no_link(src, dst, *args, **kwargs):
                    raise PermissionError(1, "Operation not permitted", str(dst))
                os.link = no_link
            i = 0
            while True:
                versions[i % 2].save(target, force=mode.startswith("force"))
                i += 1
        print(pid, flush=True)
    elif cmd == "reap":
        os.waitpid(int(rest[0]), 0)
        print("reaped", flush=True)
'''

SAVER = r'''
import sys
from fivebar_pin.result import TrajectoryResult

mode, target, source, count = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
result = TrajectoryResult.load(source)
print("ready", flush=True)
sys.stdin.readline()  # go
for _ in range(count):
    print(result.save(target, force=(mode == "force")), flush=True)
'''


def synthetic(version: int, N: int = 100, Nc: int = 4) -> TrajectoryResult:
    """A valid result (shapes, finite, time order) of about 220 kB, incompressible: the
    write and fsync of the temporary take a good part of a save."""
    rng = np.random.default_rng(version)
    nv, m, nc = 4, 2, 2
    t = np.linspace(0.0, 1.5, N + 1)
    tp = t[:-1, None] + (t[1] - t[0]) * np.array([0.15, 0.5, 0.8, 1.0])[None, :Nc]
    arrays = dict(t=t, q=rng.normal(size=(N + 1, nv)), v=rng.normal(size=(N + 1, nv)),
                  tau=rng.normal(size=(N + 1, m)), t_points=tp,
                  X_points=rng.normal(size=(N, Nc, 2 * nv)), a_points=rng.normal(size=(N, Nc, nv)),
                  tau_points=rng.normal(size=(N, Nc, m)), lam_points=rng.normal(size=(N, Nc, nc)),
                  mu=rng.normal(size=(N, 2 * nc)), x_tilde=rng.normal(size=(N, 2 * nv)),
                  w=rng.normal(size=20000))
    summary = {key: _placeholder(types) for key, types in
               getattr(result_module, "SUMMARY_SCHEMA", {}).items()}  # what load requires
    summary.update({"joint_names": ["A0", "C", "B0", "D"], "actuated_joints": ["A0", "B0"],
                    "mechanism": "fivebar", "version": version, "solved": True,
                    "checks_passed": True, "guess": {"case": "I"}})
    return TrajectoryResult(arrays, summary)


def _placeholder(types: tuple):
    """A value of the first of ``types`` (a summary field the loader checks)."""
    for kind, value in ((bool, True), (str, "x"), (int, 0), (float, 0.0), (list, []),
                        (dict, {})):
        if kind in types:
            return value
    return None


@pytest.fixture(scope="module")
def versions(tmp_path_factory):
    """The two versions the savers alternate between, saved once as sources."""
    root = tmp_path_factory.mktemp("versions")
    out = []
    for k in (0, 1):
        path = synthetic(k).save(root / f"v{k}")
        out.append((path, TrajectoryResult.load(path)))
    return out


def which_version(path: Path, versions) -> int:
    """Load ``path`` (whole, checked) and say which version it is; AssertionError if neither."""
    loaded = TrajectoryResult.load(path)
    for k, (_, v) in enumerate(versions):
        if set(loaded.arrays) == set(v.arrays) and all(
                np.array_equal(loaded.arrays[key], v.arrays[key]) for key in v.arrays) \
                and loaded.summary == v.summary:
            return k
    raise AssertionError(f"{path}: a result, but neither version")


def _env():
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


class Zygote:
    def __init__(self, script: Path, versions):
        self.proc = subprocess.Popen([sys.executable, str(script)] + [str(p) for p, _ in versions],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     env=_env())
        assert self.proc.stdout.readline().strip() == "ready"

    def ask(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


@pytest.fixture
def zygote(tmp_path, versions):
    script = tmp_path / "zygote.py"
    script.write_text(ZYGOTE)
    z = Zygote(script, versions)
    yield z
    z.close()


def temp_re(name: str) -> re.Pattern:
    """The hidden temporaries of ``name`` (result.py): ``.NAME.npz.<pid>.<random>.tmp``."""
    return re.compile(r"\." + re.escape(name) + r"\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp")


def kill_at_random(zygote: Zygote, mode: str, target: Path, rng: random.Random) -> int:
    pid = int(zygote.ask(f"fork {mode} {target}"))
    time.sleep(rng.uniform(0.0, MAX_DELAY_S))
    os.kill(pid, signal.SIGKILL)
    assert zygote.ask(f"reap {pid}") == "reaped"
    return pid


LOCK = re.compile(r"\.(?P<name>.+\.npz)\.lock")  # without hard links: result._rename_if_free


def lock_is_free(path: Path) -> bool:
    """True unless some process holds the flock of a name-lock file (a killed holder's lock
    is released by the kernel: the empty file may stay, never held)."""
    import fcntl

    fd = os.open(path, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


def leftovers(directory: Path, name: str, dead: set[int], results: re.Pattern,
              locks: list | None = None) -> tuple[list, list]:
    """(results, temporaries) in ``directory``; AssertionError for anything else, or for a
    temporary of a process that is not one of the killed ``dead``. Name locks (only without
    hard links: pass a list to collect them) must hold a killed writer's pid, or nothing."""
    tmp = temp_re(name)
    found, temps = [], []
    for path in sorted(directory.iterdir()):
        m = tmp.fullmatch(path.name)
        if m:
            assert int(m["pid"]) in dead, f"{path}: a temporary of a live or unknown process"
            temps.append(path)
        elif locks is not None and LOCK.fullmatch(path.name) and \
                results.fullmatch(LOCK.fullmatch(path.name)["name"]):
            assert lock_is_free(path), f"{path}: held after its writers were killed"
            locks.append(path)
        else:
            assert results.fullmatch(path.name), f"stray or partial file {path.name}"
            found.append(path)
    return found, temps


def sweep_by_next_save(directory: Path, target: Path, versions, temps_seen: set[str],
                       force: bool) -> None:
    """The next save (here, in this process) removes the dead savers' temporaries."""
    name = target.name
    for p in directory.iterdir():
        m = temp_re(name).fullmatch(p.name)
        if m:
            with pytest.raises(ProcessLookupError):
                os.kill(int(m["pid"]), 0)
    versions[0][1].save(target, force=force)
    left = [p.name for p in directory.iterdir() if temp_re(name).fullmatch(p.name)]
    assert not left, f"stale temporaries survived the next save: {left}"
    held = [p.name for p in directory.iterdir() if LOCK.fullmatch(p.name) and not lock_is_free(p)]
    assert not held, f"name locks still held after the next save: {held}"


def test_sigkill_while_replacing_one_name(tmp_path, zygote, versions):
    """force=True onto one name, killed at random: the name always holds version 0 or 1,
    whole, and nothing else is left but hidden temporaries of killed savers."""
    rng = random.Random(20250101)
    directory = tmp_path / "out"
    directory.mkdir()
    target = directory / "res.npz"
    versions[0][1].save(target)
    dead: set[int] = set()
    temps_seen: set[str] = set()
    kinds = set()
    kills = 0
    while kills < KILLS or (not temps_seen and kills < 3 * KILLS):
        dead.add(kill_at_random(zygote, "force", target, rng))
        kills += 1
        found, temps = leftovers(directory, "res.npz", dead, re.compile(r"res\.npz"))
        assert found == [target], found
        kinds.add(which_version(target, versions))
        temps_seen |= {p.name for p in temps}
    print(f"{kills} kills; versions seen {sorted(kinds)}; {len(temps_seen)} temporaries left "
          "behind by killed savers")
    assert temps_seen, "no kill landed while a temporary existed: raise MAX_DELAY_S or KILLS"
    sweep_by_next_save(directory, target, versions, temps_seen, force=True)


@pytest.mark.parametrize("hard_links", [True, False], ids=["hard-links", "no-hard-links"])
def test_sigkill_while_adding_names(tmp_path, zygote, versions, hard_links, monkeypatch):
    """Without force into one directory, killed at random: NAME.npz, NAME-2.npz, ... with no
    gap, each whole and one of the two versions; nothing else but hidden temporaries (and,
    without hard links, name locks of killed writers). The next save clears them all."""
    rng = random.Random(20250202 + hard_links)
    mode = "noforce" if hard_links else "noforce-nolink"
    locks: list | None = None if hard_links else []
    directory = tmp_path / "out"
    directory.mkdir()
    target = directory / "res.npz"
    names = re.compile(r"res(-(?P<k>[2-9]|[1-9]\d+))?\.npz")
    dead: set[int] = set()
    temps_seen: set[str] = set()
    checked: set[Path] = set()
    kills = 0
    while kills < KILLS or (not temps_seen and kills < 3 * KILLS):
        dead.add(kill_at_random(zygote, mode, target, rng))
        kills += 1
        found, temps = leftovers(directory, "res.npz", dead, names, locks)
        ks = sorted(int(names.fullmatch(p.name)["k"] or 1) for p in found)
        assert ks == list(range(1, len(ks) + 1)), f"names with a gap: {ks}"
        for path in set(found) - checked:
            which_version(path, versions)
        checked |= set(found)
        temps_seen |= {p.name for p in temps}
    for path in checked:  # no result was altered afterwards
        which_version(path, versions)
    print(f"{kills} kills; {len(checked)} results; {len(temps_seen)} temporaries"
          + ("" if hard_links else f", {len(set(locks))} name locks") + " left behind")
    assert temps_seen, "no kill landed while a temporary existed: raise MAX_DELAY_S or KILLS"
    if not hard_links:  # the next save in this process has no hard links either
        def no_hard_links(src, dst, *args, **kwargs):
            raise PermissionError(errno.EPERM, "Operation not permitted", str(dst))
        monkeypatch.setattr(result_module.os, "link", no_hard_links)
    sweep_by_next_save(directory, target, versions, temps_seen, force=False)
    monkeypatch.undo()


def _savers(tmp_path, versions, mode: str, target: Path, count: int):
    script = tmp_path / "saver.py"
    script.write_text(SAVER)
    procs = [subprocess.Popen([sys.executable, str(script), mode, str(target), str(src), str(count)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_env())
             for src, _ in versions]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:  # go, as nearly at once as two pipes allow
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = []
    for p in procs:
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 0
        outs.append([Path(line) for line in out.split()])
    return outs


def test_two_processes_save_one_name_without_force(tmp_path, versions):
    """Two processes save to one name at the same moment, repeatedly: every save survives
    under its own name (NAME.npz, NAME-2.npz, ...), each whole and the version its process
    saved."""
    directory = tmp_path / "out"
    directory.mkdir()
    target = directory / "res.npz"
    count = 12
    outs = _savers(tmp_path, versions, "noforce", target, count)
    paths = [p for out in outs for p in out]
    assert len(set(paths)) == 2 * count, "two saves got the same name"
    expected = {target} | {directory / f"res-{k}.npz" for k in range(2, 2 * count + 1)}
    assert set(paths) == expected
    assert set(directory.iterdir()) == expected  # no temporaries left
    for k, out in enumerate(outs):
        for path in out:
            assert which_version(path, versions) == k
    first = {out[0] for out in outs}
    assert first <= {target, directory / "res-2.npz", directory / "res-3.npz"}  # both raced


def test_two_processes_replace_one_name(tmp_path, versions):
    """Two processes replace one name (force) at the same moment: it ends whole, one of the two."""
    directory = tmp_path / "out"
    directory.mkdir()
    target = directory / "res.npz"
    outs = _savers(tmp_path, versions, "force", target, 10)
    assert all(p == target for out in outs for p in out)
    assert list(directory.iterdir()) == [target]
    assert which_version(target, versions) in (0, 1)


# ---------------------------------------------------------------------- bugs found (regressions)
def test_without_hard_links_a_failed_save_leaves_no_empty_result(tmp_path, versions,
                                                                 monkeypatch):
    def no_hard_links(src, dst, *args, **kwargs):  # vfat, exFAT, some network mounts
        raise PermissionError(errno.EPERM, "Operation not permitted", str(dst))

    real_replace = os.replace

    def replace(src, dst, *args, **kwargs):  # the rename onto the reserved name fails
        if Path(dst).name == "res.npz":
            raise OSError(errno.EIO, "Input/output error", str(dst))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(result_module.os, "link", no_hard_links)
    monkeypatch.setattr(result_module.os, "replace", replace)
    try:
        with pytest.raises(OSError):
            versions[0][1].save(tmp_path / "res")
    finally:
        monkeypatch.undo()
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == [], f"a failed save left {left} (res.npz: {(tmp_path / 'res.npz').stat().st_size} bytes)"


def test_without_hard_links_saves_still_never_overwrite(tmp_path, versions, monkeypatch):
    """The fallback path itself works: distinct names, whole files."""
    def no_hard_links(src, dst, *args, **kwargs):
        raise PermissionError(errno.EPERM, "Operation not permitted", str(dst))

    monkeypatch.setattr(result_module.os, "link", no_hard_links)
    paths = [versions[k % 2][1].save(tmp_path / "res") for k in range(3)]
    monkeypatch.undo()
    assert [p.name for p in paths] == ["res.npz", "res-2.npz", "res-3.npz"]
    assert [which_version(p, versions) for p in paths] == [0, 1, 0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res-2.npz", "res-3.npz", "res.npz"]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_without_hard_links_two_writers_never_take_one_name(tmp_path, monkeypatch):
    """Two writers (threads here, to interleave deterministically; processes in life), a dead
    writer's old lock file already there: C takes the directory's flock and pauses just
    before its rename; B, meanwhile, must wait for the lock (never broken: the kernel
    releases a dead holder's flock) and then find the name taken. (A regression test of the earlier
    pid-in-a-lock-file protocol, where B unlinked C's fresh lock and both took the name.)"""
    import threading

    target = tmp_path / "res.npz"
    (tmp_path / ".res.npz.lock").write_text(str(_dead_pid()))  # the old protocol's leftover
    c_at_rename, b_started = threading.Event(), threading.Event()
    real_replace = os.replace

    def replace(src, dst, *args, **kwargs):
        if threading.current_thread().name == "C" and Path(dst) == target:
            c_at_rename.set()  # C holds the lock and found the name free
            assert b_started.wait(10)
            time.sleep(0.3)  # B runs meanwhile: it must block on the lock
        return real_replace(src, dst, *args, **kwargs)

    def no_hard_links(src, dst, *args, **kwargs):
        raise PermissionError(errno.EPERM, "Operation not permitted", str(dst))

    monkeypatch.setattr(result_module.os, "replace", replace)
    monkeypatch.setattr(result_module.os, "link", no_hard_links)
    got = {}

    def save(name, data):
        if name == "B":
            b_started.set()
        got[name] = result_module.place_file(target, data)

    c = threading.Thread(target=save, args=("C", b"written by C"), name="C")
    b = threading.Thread(target=save, args=("B", b"written by B"), name="B")
    c.start()
    assert c_at_rename.wait(10)
    b.start()
    b.join(20)
    c.join(20)
    monkeypatch.undo()
    contents = sorted(p.read_bytes() for p in tmp_path.glob("res*.npz"))
    assert got["B"] != got["C"], f"both saves returned {got['B']}"
    assert contents == [b"written by B", b"written by C"], contents
