"""Bad inputs and faults of the ``fastslam`` command (see :mod:`bad_input`).

Families, each a block below: the command line (exit status 2), log files
(missing, empty, truncated, corrupt, another format, another schema version,
non-finite values, wrong shapes, absurd declared sizes, ids that match
nothing), outputs (existing, not the kit's, folders, under a file,
unwritable), memory bounds, scenarios, the public data sets (corrupt copies
in the case's folder, never the originals), and interrupts (SIGINT and
SIGTERM at different moments). Every case runs one command a user could
type; logs are small synthetic ones and recordings use a tiny scenario.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import struct
import zipfile
from pathlib import Path

import numpy as np

from bad_input import Case, Context

CASES: list[Case] = []

LOG_FIELDS = ("t", "u", "initial_pose", "truth", "obs_index", "obs_z", "obs_id", "landmark_id", "landmark_xy", "alpha", "Q")

#: A scenario that records in about a second: a 6 m square with four posts.
TINY = """
name = "tiny"
[run]
duration = {duration}
[robot]
speed = 1.0
lookahead = 1.5
[path]
waypoints = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]]
closed = true
{loops}
[landmarks]
positions = [[3.0, -2.5], [8.5, 3.0], [3.0, 8.5], [-2.5, 3.0]]
"""


def add(name: str, argv: str | tuple[str, ...], code: int, message: str, setup=None, **kw) -> None:
    """Add a case; ``argv`` is one string split on spaces (words with spaces: pass a tuple)."""
    words = tuple(argv.split()) if isinstance(argv, str) else argv
    CASES.append(Case(name=name, argv=words, code=code, message=message, setup=setup, **kw))


# ------------------------------------------------------------------ helpers
def _arrays(ctx: Context) -> dict[str, np.ndarray]:
    with np.load(ctx.log(), allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _header(data: dict[str, np.ndarray]) -> dict:
    return json.loads(data["__header__"].tobytes().decode())


def _save(ctx: Context, name: str, data: dict[str, np.ndarray]) -> Path:
    path = ctx.tmp / name
    with open(path, "wb") as f:  # np.savez on a file object: the name is kept as given
        np.savez_compressed(f, **data)
    return path


def copy_log(name: str = "run.npz"):
    def setup(ctx: Context) -> None:
        shutil.copyfile(ctx.log(), ctx.tmp / name)

    return setup


def log_with(name: str = "bad.npz", header: dict | None = None, drop: tuple[str, ...] = (), edit=None, **arrays):
    """A copy of the shared log with header keys, arrays replaced, arrays dropped or ``edit(data)`` applied."""

    def setup(ctx: Context) -> None:
        data = _arrays(ctx)
        if header is not None:
            h = _header(data)
            h.update(header)
            data["__header__"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
        for k, v in arrays.items():
            data[k] = v(data) if callable(v) else v
        if edit is not None:
            edit(data)
        for k in drop:
            data.pop(k)
        _save(ctx, name, data)

    return setup


def raw_header(name: str, payload: bytes):
    """A copy of the shared log whose header holds ``payload`` (not a kit header)."""
    return log_with(name, __header__=lambda d: np.frombuffer(payload, dtype=np.uint8))


def bytes_file(name: str, content: bytes | None = None, *, from_log=None):
    """A file with ``content``, or ``from_log(bytes of the shared log)``."""

    def setup(ctx: Context) -> None:
        path = ctx.tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(from_log(ctx.log().read_bytes()) if from_log is not None else content)

    return setup


def _npy_header(shape: tuple[int, ...], descr: str) -> bytes:
    """The header of a version-1.0 ``.npy`` member declaring ``shape`` (no data follows)."""
    text = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode("latin1")
    pad = 64 - (10 + len(text) + 1) % 64
    text = text + b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text


def declaring(name: str, **shapes: tuple[tuple[int, ...], str]):
    """A copy of the shared log whose arrays ``shapes`` declare absurd sizes (headers only, a few kB on disk)."""

    def setup(ctx: Context) -> None:
        data = _arrays(ctx)
        path = ctx.tmp / name
        with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
            for k, v in data.items():
                if k not in shapes:
                    with zf.open(k + ".npy", "w") as f:
                        np.lib.format.write_array(f, v)
            for k, declared in shapes.items():
                zf.writestr(k + ".npy", _npy_header(*declared) + b"\0" * 64)

    return setup


def files(**content: str | bytes):
    """Files (by path relative to the case's folder) with the given text or bytes."""

    def setup(ctx: Context) -> None:
        for rel, text in content.items():
            path = ctx.tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(text if isinstance(text, bytes) else text.encode())

    return setup


def _zip_with(path: Path, name: str, text: str) -> None:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(name, text)


def both(*setups):
    def setup(ctx: Context):
        extra: list[str] = []
        for s in setups:
            extra += s(ctx) or []
        return extra

    return setup


def earlier_demo(folder: str = "prev", marker: bool = True):
    """A folder with what an earlier demo wrote (or, without ``marker``, a user's folder with the same names)."""

    def setup(ctx: Context) -> None:
        out = ctx.tmp / folder
        out.mkdir()
        shutil.copyfile(ctx.log(), out / "log.npz")
        (out / "metrics.json").write_text('{"score": {"path_rmse": 0.5}}\n')
        (out / "estimate.png").write_bytes(b"\x89PNG\r\n\x1a\nold estimate")
        (out / "animation.gif").write_bytes(b"GIF89a old animation")
        if marker:
            (out / ".fastslam-demo").write_text("written by `fastslam demo`\n")
        else:
            (out / "thesis.tex").write_text("precious")

    return setup


def long_log(name: str = "long.npz", n_steps: int = 2000):
    """A synthetic log of ``n_steps`` steps (the filter and the animation take a while)."""

    def setup(ctx: Context) -> None:
        from sim.log import save_log
        from sim.synthetic import SyntheticWorld, simulate

        save_log(simulate(SyntheticWorld(n_steps=n_steps), rng=0), ctx.tmp / name)

    return setup


def tiny_toml(name: str = "tiny.toml", duration: float = 3.0, loops: str = "loops = 1", extra: str = ""):
    """The tiny scenario with another duration or number of loops, and ``extra`` TOML appended."""

    def setup(ctx: Context) -> None:
        (ctx.tmp / name).write_text(TINY.format(duration=duration, loops=loops) + extra)

    return setup


#: A box across the first side of the tiny square: the robot gets stuck after about 20 s.
BLOCKED = "[boxes]\nitems = [[3.0, 0.0, 1.0, 4.0, 0.0]]\n"


# the data sets: a copy of one data set's files in the case's folder, then one change
_DATA_FILES = {
    "freiburg": ("freiburg_robot_mapping", ("world.dat", "sensor_data.dat")),
    "mrclam": ("mrclam/MRCLAM_Dataset6", ("Barcodes.dat", "Landmark_Groundtruth.dat", "Robot1_Odometry.dat",
                                          "Robot1_Measurement.dat", "Robot1_Groundtruth.dat")),
    "victoria_park": ("victoria_park", ("measurements.dat", "inputs.dat", "gps.dat")),
}


def dataset_copy(name: str, change=None):
    """Copy data set ``name`` into ``{tmp}/data`` and apply ``change(folder)``; adds ``--data-root {tmp}/data``."""

    def setup(ctx: Context) -> list[str]:
        folder, names = _DATA_FILES[name]
        dest = ctx.tmp / "data" / folder
        dest.mkdir(parents=True)
        for n in names:
            shutil.copyfile(ctx.data / folder / n, dest / n)
        if change is not None:
            change(dest)
        return ["--data-root", str(ctx.tmp / "data")]

    return setup


def _replace_line(file: str, number: int, text: str):
    def change(folder: Path) -> None:
        lines = (folder / file).read_text().splitlines(keepends=True)
        lines[number - 1] = text + "\n"
        (folder / file).write_text("".join(lines))

    return change


def _write(file: str, text: str | bytes):
    def change(folder: Path) -> None:
        path = folder / file
        path.write_bytes(text if isinstance(text, bytes) else text.encode())

    return change


def _edit_lines(file: str, fn):
    def change(folder: Path) -> None:
        path = folder / file
        path.write_text(fn(path.read_text()))

    return change


DEMO = "fastslam demo --no-progress -M 5 --no-animation --out {tmp}/out"
LOG = "--log {tmp}/bad.npz"

# ======================================================== the command line (2)
add("cli-no-command", "fastslam", 2, r"required: COMMAND")
add("cli-unknown-command", "fastslam frobnicate", 2, r"invalid choice: 'frobnicate'")
add("cli-demo-unknown-option", "fastslam demo --velocity 5", 2, r"unrecognized arguments: --velocity")
for value, why in (("0", "zero"), ("-5", "negative"), ("nan", "nan"), ("1e3", "float-text"), ("", "empty"), ("ten", "word")):
    add(f"demo-M-{why}", ("fastslam", "demo", "-M", value), 2, r"-M/--particles: expected a positive integer")
add("demo-M-missing-value", "fastslam demo -M", 2, r"-M/--particles: expected one argument")
for value, why in (("0", "zero"), ("100000", "above-bound"), ("inf", "inf"), ("-3", "negative")):
    add(f"demo-frames-{why}", f"fastslam demo --frames {value}", 2, r"--frames: expected an integer in 1\.\.2000")
for value, why in (("-1", "negative"), (str(2**64), "above-int64"), ("nan", "nan"), ("1.5", "fraction")):
    add(f"demo-seed-{why}", f"fastslam demo --seed {value}", 2, r"--seed: expected an integer in 0\.\.")
add("demo-robot-zero", "fastslam demo --dataset mrclam --robot 0", 2, r"--robot: expected an integer in 1\.\.5, got 0")
add("demo-robot-six", "fastslam demo --dataset mrclam --robot 6", 2, r"--robot: expected an integer in 1\.\.5, got 6")
add("demo-robot-without-mrclam", "fastslam demo --robot 2 --log x.npz", 2, r"--robot applies only to --dataset mrclam")
add("demo-mrclam-dataset-zero", "fastslam demo --dataset mrclam --mrclam-dataset 0", 2, r"--mrclam-dataset: expected an integer in 1\.\.9")
add("demo-mrclam-dataset-with-freiburg", "fastslam demo --dataset freiburg --mrclam-dataset 7", 2, r"--mrclam-dataset applies only to --dataset mrclam")
add("demo-data-root-without-dataset", "fastslam demo --data-root {tmp}", 2, r"--data-root applies only to --dataset")
add("demo-gui-with-log", "fastslam demo --gui --log x.npz", 2, r"--gui shows a recording; it does nothing with --log")
add("demo-frames-with-no-animation", "fastslam demo --frames 20 --no-animation", 2, r"--frames .* does nothing with --no-animation")
add("demo-unknown-variant", "fastslam demo --variant 3.0", 2, r"--variant: invalid choice: '3.0'")
add("demo-unknown-map", "fastslam demo --map list", 2, r"--map: invalid choice: 'list'")
add("demo-unknown-association", "fastslam demo --association nearest", 2, r"--association: invalid choice")
add("demo-unknown-dataset", "fastslam demo --dataset kitti", 2, r"--dataset: invalid choice: 'kitti'")
add("demo-log-and-dataset", "fastslam demo --log x.npz --dataset freiburg", 2, r"not allowed with argument")
add("demo-empty-out", ("fastslam", "demo", "--out", ""), 2, r"--out: expected a folder name")
add("record-no-out", "fastslam record loop", 2, r"required: --out")
add("record-seed-negative", "fastslam record loop --out x.npz --seed -3", 2, r"--seed: expected an integer in 0\.\.")
for value, why in (("0", "zero"), ("nan", "nan"), ("inf", "inf"), ("-2", "negative"), ("1e9", "above-bound")):
    add(f"record-duration-{why}", f"fastslam record loop --out x.npz --duration {value}", 2, r"--duration: expected")
add("record-empty-out", ("fastslam", "record", "loop", "--out", " "), 2, r"--out: expected a file name")
add("show-no-log", "fastslam show --out x.png", 2, r"required: LOG")
add("show-step-negative", "fastslam show x.npz --out x.png --step -1", 2, r"--step: expected an integer in 0\.\.")
add("show-step-word", "fastslam show x.npz --out x.png --step middle", 2, r"--step: expected an integer")
add("render-width-zero", "fastslam render loop --out x.png --width 0", 2, r"--width: expected an integer in 16\.\.4096")
add("render-height-huge", "fastslam render loop --out x.png --height 100000", 2, r"--height: expected an integer in 16\.\.4096")
add("render-width-nan", "fastslam render loop --out x.png --width nan", 2, r"--width: expected an integer")

# ================================================================ log files (1)
add("demo-log-missing", f"{DEMO} --log {{tmp}}/missing.npz", 1, r"^fastslam demo: no log file at .*missing\.npz")
add("show-log-missing", "fastslam show {tmp}/missing.npz --out {tmp}/x.png", 1, r"^fastslam show: no log file at .*missing\.npz")
add("demo-log-is-a-folder", f"{DEMO} --log {{tmp}}/logs.npz", 1, r"logs\.npz is a folder, not a log file",
    setup=lambda ctx: (ctx.tmp / "logs.npz").mkdir() and None)
add("demo-log-is-a-fifo", f"{DEMO} --log {{tmp}}/pipe.npz", 1, r"pipe\.npz is not a regular file", setup=lambda ctx: os.mkfifo(ctx.tmp / "pipe.npz"))
add("show-log-empty-file", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"bad\.npz is empty \(0 bytes\)", setup=bytes_file("bad.npz", b""))
add("demo-log-truncated-half", f"{DEMO} {LOG}", 1, r"bad\.npz is not a readable fastslam-kit log \(truncated or corrupt",
    setup=bytes_file("bad.npz", from_log=lambda b: b[: len(b) // 2]))
add("show-log-truncated-tail", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"truncated or corrupt",
    setup=bytes_file("bad.npz", from_log=lambda b: b[:-30]))
add("demo-log-corrupt-bytes", f"{DEMO} {LOG}", 1, r"truncated or corrupt",
    setup=bytes_file("bad.npz", from_log=lambda b: b[:2000] + bytes(x ^ 0x5A for x in b[2000:4000]) + b[4000:]))
add("demo-log-random-bytes", f"{DEMO} {LOG}", 1, r"bad\.npz is not a fastslam-kit log: it is not an \.npz archive",
    setup=bytes_file("bad.npz", np.random.default_rng(0).bytes(3000)))
add("show-log-renamed-text-file", "fastslam show {tmp}/notes.npz --out {tmp}/x.png", 1, r"notes\.npz is not a fastslam-kit log: it is a text file",
    setup=bytes_file("notes.npz", b"my notes on the lab\nsecond line\n"))
add("demo-log-renamed-npy", f"{DEMO} {LOG}", 1, r"is a single NumPy array \(\.npy\), not a fastslam-kit log",
    setup=lambda ctx: np.save(ctx.tmp / "bad.npy", np.arange(5)) or (ctx.tmp / "bad.npy").rename(ctx.tmp / "bad.npz") and None)
add("show-log-renamed-png", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"binary data of another format",
    setup=bytes_file("bad.npz", b"\x89PNG\r\n\x1a\n" + bytes(100)))
add("demo-log-gzip", f"{DEMO} {LOG}", 1, r"is gzip-compressed", setup=bytes_file("bad.npz", b"\x1f\x8b\x08\x00" + bytes(50)))
add("demo-log-foreign-npz", f"{DEMO} {LOG}", 1, r"bad\.npz is not a fastslam-kit log \(no header\)",
    setup=lambda ctx: _save(ctx, "bad.npz", {"x": np.arange(3), "y": np.ones((2, 2))}) and None)
add("show-log-zip-of-other-files", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"holds 'readme\.txt', which is not a NumPy array",
    setup=lambda ctx: _zip_with(ctx.tmp / "bad.npz", "readme.txt", "hello"))
add("demo-log-newer-schema", f"{DEMO} {LOG}", 1, r"log schema version 2, written by a newer kit; this kit reads version 1: update the kit",
    setup=log_with(header={"version": 2}))
add("demo-log-version-text", f"{DEMO} {LOG}", 1, r'log schema version "one"; this kit reads version 1', setup=log_with(header={"version": "one"}))
add("show-log-other-schema", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r'not a fastslam-kit log \(schema "someone-else/log"',
    setup=log_with(header={"schema": "someone-else/log"}))
add("demo-log-header-not-json", f"{DEMO} {LOG}", 1, r"the log header is not valid JSON", setup=raw_header("bad.npz", b"{not json"))
add("show-log-header-a-list", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"not a fastslam-kit log \(schema null", setup=raw_header("bad.npz", b"[1, 2]"))
add("demo-log-header-without-source", f"{DEMO} {LOG}", 1, r"malformed log header \(no 'source'\)", setup=log_with(edit=lambda d: d.update(
    __header__=np.frombuffer(json.dumps({k: v for k, v in _header(d).items() if k != "source"}).encode(), dtype=np.uint8))))
add("demo-log-missing-field", f"{DEMO} {LOG}", 1, r"the log lacks the fields obs_z", setup=log_with(drop=("obs_z",)))
add("demo-log-nan-time", f"{DEMO} {LOG}", 1, r"field 't' holds nan or inf values", setup=log_with(t=lambda d: np.where(np.arange(len(d["t"])) == 7, np.nan, d["t"])))
add("show-log-inf-odometry", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"field 'u' holds nan or inf", setup=log_with(u=lambda d: np.where(np.arange(d["u"].size).reshape(d["u"].shape) == 4, np.inf, d["u"])))
add("demo-log-inf-truth", f"{DEMO} {LOG}", 1, r"field 'truth' holds inf values", setup=log_with(truth=lambda d: d["truth"] + np.inf))
add("show-log-nan-observation", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"field 'obs_z' holds nan or inf",
    setup=log_with(obs_z=lambda d: np.vstack([d["obs_z"][:-1], [[np.nan, 0.0]]])))
add("demo-log-nan-noise", f"{DEMO} {LOG}", 1, r"field 'Q' holds nan or inf", setup=log_with(Q=np.full((2, 2), np.nan)))
add("demo-log-wrong-shape", f"{DEMO} {LOG}", 1, r"field 'u' has shape \(60, 2\), expected \(60, 3\)", setup=log_with(u=lambda d: d["u"][:, :2]))
add("show-log-obs-index-beyond", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"obs_index must run from 0 to the number of observations",
    setup=log_with(obs_index=lambda d: d["obs_index"] + np.r_[np.zeros(len(d["obs_index"]) - 1, int), 5]))
add("demo-log-text-times", f"{DEMO} {LOG}", 1, r"field 't' must hold real numbers, got dtype <U", setup=log_with(t=lambda d: d["t"].astype(str)))
add("demo-log-pickled-objects", f"{DEMO} {LOG}", 1, r"array 'obs_id' holds Python objects \(pickled data\)",
    setup=declaring("bad.npz", obs_id=((142,), "|O")))
add("show-log-declares-25M-landmarks", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"declares 25000000 landmarks; a log may hold at most 100000",
    setup=declaring("bad.npz", landmark_id=((25_000_000,), "<i8"), landmark_xy=((25_000_000, 2), "<f8")))
add("demo-log-declares-a-trillion-observations", f"{DEMO} {LOG}", 1, r"declares 1000000000000 observations",
    setup=declaring("bad.npz", obs_z=((10**12, 2), "<f8"), obs_id=((10**12,), "<i8")))
add("show-log-declares-terabytes-of-scans", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1,
    r"declares [0-9.]+ (GB|TB) of arrays \('scans\.ranges' has shape \(1000000, 16384\)\); reading it needs more than",
    setup=declaring("bad.npz", **{"scans.ranges": ((1_000_000, 16_384), "<f8")}))
add("demo-log-negative-ids", f"{DEMO} {LOG}", 1, r"observation ids must be landmark ids \(>= 0\) or -1 \(unknown\), found -7",
    setup=log_with(obs_id=lambda d: np.where(np.arange(len(d["obs_id"])) == 3, -7, d["obs_id"])))
add("demo-log-ids-match-no-landmark", f"{DEMO} {LOG}", 1, r"none of the landmark ids observed in .*bad\.npz \(1000, 1001, .*\) is one of its 20 landmarks",
    setup=log_with(obs_id=lambda d: d["obs_id"] + 1000))
add("demo-log-all-ids-unknown", f"{DEMO} {LOG}", 1, r"has no landmark ids .*run it with --association ml", setup=log_with(obs_id=lambda d: np.full_like(d["obs_id"], -1)))


def _no_observations(d: dict) -> None:
    d["obs_z"], d["obs_id"], d["obs_index"] = np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros_like(d["obs_index"])


add("demo-log-no-observations", f"{DEMO} {LOG}", 1, r"has no observations \(no landmark sightings in its 60 steps\): FastSLAM has nothing to map",
    setup=log_with(edit=_no_observations))
add("demo-log-no-observations-ml", f"{DEMO} --association ml {LOG}", 1, r"has no observations", setup=log_with(edit=_no_observations))
add("show-log-fov-too-wide", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"fov must be in \(0, 2 pi\] rad, got 100", setup=log_with(header={"fov": 100}))
add("demo-log-max-range-nan", f"{DEMO} {LOG}", 1, r"malformed log header \('max_range' must be a number, got \"nan\"\)", setup=log_with(header={"max_range": "nan"}))
add("demo-log-Q-not-positive-definite", f"{DEMO} {LOG}", 1, r"Q must be symmetric positive definite", setup=log_with(Q=np.diag([1.0, -1.0])))
add("show-log-duplicate-landmarks", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"landmark ids must be unique",
    setup=log_with(landmark_id=lambda d: np.zeros_like(d["landmark_id"])))
add("show-log-scans-without-arrays", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"the lidar scans lack the fields step, angles",
    setup=log_with(header={"scans": {"max_range": 10.0, "min_range": 0.1, "sigma": 0.01}}))
add("demo-log-scans-header-incomplete", f"{DEMO} {LOG}", 1, r"malformed log header \(no 'sigma'\)", setup=log_with(
    header={"scans": {"max_range": 10.0, "min_range": 0.1}}, **{"scans.step": np.arange(3), "scans.angles": np.zeros(4),
                                                              "scans.ranges": np.ones((3, 4), np.float32), "scans.hit_id": np.zeros((3, 4), np.int32)}))
add("show-log-scan-nan-ranges", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"scan ranges must be non-negative", setup=log_with(
    header={"scans": {"max_range": 10.0, "min_range": 0.1, "sigma": 0.01}}, **{"scans.step": np.arange(3), "scans.angles": np.zeros(4),
                                                                               "scans.ranges": np.full((3, 4), np.nan, np.float32), "scans.hit_id": np.zeros((3, 4), np.int32)}))
add("demo-log-absurd-odometry", f"{DEMO} {LOG}", 1, r"field 'u' holds absurd values \(beyond \+-1e\+07\), e\.g\. 1e\+308",
    setup=log_with(u=lambda d: np.where(np.arange(d["u"].size).reshape(d["u"].shape) == 4, 1e308, d["u"])))
add("show-log-malformed-walls", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"world 'walls' must be a list of \[x0, y0, x1, y1\], got shape \(1, 3\)",
    setup=log_with(header={"world": {"walls": [[0, 0, 1]]}}))
add("show-log-version-true", "fastslam show {tmp}/bad.npz --out {tmp}/x.png", 1, r"log schema version true; this kit reads version 1", setup=log_with(header={"version": True}))
add("show-step-beyond-the-log", "fastslam show {tmp}/run.npz --out {tmp}/x.png --step 60", 1, r"--step must be in 0\.\.59, got 60", setup=copy_log())

# ================================================================== outputs (1)
add("show-out-exists", "fastslam show {tmp}/run.npz --out {tmp}/pic.png", 1, r"^fastslam show: .*pic\.png exists; pass --force to replace it",
    setup=both(copy_log(), files(**{"pic.png": b"\x89PNG\r\n\x1a\nmine"})))
add("show-out-exists-suffix-added", "fastslam show {tmp}/run.npz --out {tmp}/pic", 1, r"pic\.png exists; pass --force",
    setup=both(copy_log(), files(**{"pic.png": b"\x89PNG\r\n\x1a\nmine"})))
add("show-force-over-a-text-file", "fastslam show {tmp}/run.npz --out {tmp}/notes.png --force", 1, r"notes\.png exists and is not a PNG picture; not replacing it, even with --force",
    setup=both(copy_log(), files(**{"notes.png": "my notes"})))
add("show-out-is-a-folder", "fastslam show {tmp}/run.npz --out {tmp}/figs", 1, r"--out .*figs is a folder; give a file name",
    setup=both(copy_log(), lambda ctx: (ctx.tmp / "figs").mkdir() and None))
add("show-out-png-is-a-folder", "fastslam show {tmp}/run.npz --out {tmp}/figs.png --force", 1, r"figs\.png is a folder",
    setup=both(copy_log(), lambda ctx: (ctx.tmp / "figs.png").mkdir() and None))
add("show-out-under-a-file", "fastslam show {tmp}/run.npz --out {tmp}/notes.txt/x.png", 1, r"cannot write to .*notes\.txt: .*notes\.txt is a file, not a folder",
    setup=both(copy_log(), files(**{"notes.txt": "hello"})))
add("show-out-unwritable-folder", "fastslam show {tmp}/run.npz --out /sys/fastslam-x.png", 1, r"cannot write to /sys: folder /sys is not writable", setup=copy_log())
add("render-out-exists", "fastslam render loop --out {tmp}/world.png", 1, r"world\.png exists; pass --force",
    setup=files(**{"world.png": b"\x89PNG\r\n\x1a\nmine"}), needs="pybullet")
add("render-force-over-a-text-file", "fastslam render loop --out {tmp}/world.png --force", 1, r"world\.png exists and is not a PNG picture",
    setup=files(**{"world.png": "not a picture"}), needs="pybullet")
add("render-out-under-a-file", "fastslam render loop --out {tmp}/f/x/world.png", 1, r"is a file, not a folder", setup=files(f="a file"), needs="pybullet")
add("record-out-exists", "fastslam record {tmp}/tiny.toml --out {tmp}/run.npz", 1, r"run\.npz exists; pass --force",
    setup=both(copy_log(), tiny_toml()), needs="pybullet")
add("record-force-over-a-text-file", "fastslam record {tmp}/tiny.toml --out {tmp}/thesis.npz --force", 1, r"thesis\.npz exists and is not an \.npz archive; not replacing it",
    setup=both(tiny_toml(), files(**{"thesis.npz": "chapter one"})), needs="pybullet")
add("record-out-unwritable", "fastslam record {tmp}/tiny.toml --out /proc/fastslam-run.npz", 1, r"cannot write to /proc: folder /proc is not writable",
    setup=tiny_toml(), needs="pybullet")
add("record-out-under-a-file", "fastslam record {tmp}/tiny.toml --out {tmp}/tiny.toml/run.npz", 1, r"tiny\.toml is a file, not a folder",
    setup=tiny_toml(), needs="pybullet")
add("record-gui-without-display", "fastslam record {tmp}/tiny.toml --out {tmp}/run.npz --gui", 1, r"--gui needs a display \(DISPLAY is not set\)",
    setup=tiny_toml(), needs="pybullet", env={"DISPLAY": "", "WAYLAND_DISPLAY": ""})
add("demo-gui-without-display", "fastslam demo --gui --out {tmp}/out", 1, r"^fastslam demo: --gui needs a display", env={"DISPLAY": "", "WAYLAND_DISPLAY": ""})
add("record-gui-display-unreachable", "fastslam record {tmp}/tiny.toml --out {tmp}/run.npz --gui", 1, r"--gui needs a display \(no X server answers on DISPLAY=':99'\)",
    setup=tiny_toml(), needs="pybullet", env={"DISPLAY": ":99"})
add("demo-gui-display-unreachable", "fastslam demo --gui --out {tmp}/out", 1, r"--gui needs a display \(no X server answers", env={"DISPLAY": ":99"})
add("demo-out-is-a-file", "fastslam demo --no-progress -M 5 --out {tmp}/run.npz --log {tmp}/run.npz", 1, r"output path .*run\.npz exists and is not a folder", setup=copy_log())
add("demo-out-under-a-file", "fastslam demo --no-progress -M 5 --out {tmp}/run.npz/out --log {tmp}/run.npz", 1, r"run\.npz is a file, not a folder", setup=copy_log())
add("demo-out-foreign-folder", "fastslam demo --no-progress -M 5 --out {tmp}/thesis --log {tmp}/run.npz", 1, r"output folder .*thesis holds files the demo did not write; .* pass --force",
    setup=both(copy_log(), files(**{"thesis/main.tex": "precious"})))
add("demo-out-unwritable-before-recording", "fastslam demo --no-progress -M 5 --scenario {tmp}/tiny.toml --out /proc/fastslam-demo", 1,
    r"cannot write to /proc/fastslam-demo: folder /proc is not writable", setup=tiny_toml())
add("demo-force-kit-name-is-a-folder", "fastslam demo --no-progress -M 5 --force --out {tmp}/prev --log {tmp}/run.npz", 1, r"prev/estimate\.png is not a regular file",
    setup=both(copy_log(), files(**{"prev/estimate.png/keep": "x"})))
add("demo-M-billion-on-a-log", "fastslam demo --no-progress -M 1000000000 --log {tmp}/run.npz --out {tmp}/out", 1,
    r"-M 1000000000 on .*run\.npz would need about [0-9.]+ (TB|PB) of memory \(history .*\); [0-9.]+ [GMT]B are available: use at most about \d+ particles",
    setup=copy_log())
add("demo-M-billion-before-recording", "fastslam demo --no-progress -M 1000000000 --out {tmp}/out", 1,
    r"-M 1000000000 on scenario 'loop' would need about [0-9.]+ (TB|PB) of memory")
add("demo-M-huge-under-ml", "fastslam demo --no-progress -M 30000000 --association ml --log {tmp}/run.npz --out {tmp}/out", 1,
    r"would need about .* of memory .*use at most about \d+ particles", setup=copy_log())

# ================================================================ scenarios (1)
add("demo-unknown-scenario", "fastslam demo --scenario nope --out {tmp}/out", 1, r"unknown scenario 'nope': shipped scenarios are ambiguous, lidar, loop, park")
add("record-unknown-scenario", "fastslam record nope --out {tmp}/x.npz", 1, r"^fastslam record: unknown scenario 'nope'")
add("render-unknown-scenario", "fastslam render lop --out {tmp}/x.png", 1, r"^fastslam render: unknown scenario 'lop'")
add("record-missing-toml", "fastslam record {tmp}/missing.toml --out {tmp}/x.npz", 1, r"missing\.toml: no such scenario file")
add("demo-malformed-toml", "fastslam demo --scenario {tmp}/bad.toml --out {tmp}/out", 1, r"bad\.toml: malformed TOML", setup=files(**{"bad.toml": "[path\n"}))
add("record-malformed-toml", "fastslam record {tmp}/bad.toml --out {tmp}/x.npz", 1, r"bad\.toml: malformed TOML", setup=files(**{"bad.toml": "name = \n"}))
add("render-wrong-type", "fastslam render {tmp}/bad.toml --out {tmp}/x.png", 1, r"key 'robot\.speed': expected a number, got 'fast'",
    setup=files(**{"bad.toml": "[path]\nwaypoints = [[0, 0], [1, 0]]\n[robot]\nspeed = 'fast'\n"}))
add("record-unknown-key", "fastslam record {tmp}/bad.toml --out {tmp}/x.npz", 1, r"key 'robot\.sped': unknown key",
    setup=files(**{"bad.toml": "[path]\nwaypoints = [[0, 0], [1, 0]]\n[robot]\nsped = 1.0\n"}))
add("record-nan-in-toml", "fastslam record {tmp}/bad.toml --out {tmp}/x.npz", 1, r"key 'robot\.speed': must be finite, got nan",
    setup=files(**{"bad.toml": "[path]\nwaypoints = [[0, 0], [1, 0]]\n[robot]\nspeed = nan\n"}))
add("record-out-of-range-in-toml", "fastslam record {tmp}/bad.toml --out {tmp}/x.npz", 1, r"key 'run\.duration': must be in \(0, 7200\], got 1e\+06",
    setup=files(**{"bad.toml": "[run]\nduration = 1e6\n[path]\nwaypoints = [[0, 0], [1, 0]]\n"}))
add("record-empty-toml", "fastslam record {tmp}/bad.toml --out {tmp}/x.npz", 1, r"key 'path': is required", setup=files(**{"bad.toml": ""}))
add("record-toml-is-a-folder", "fastslam record {tmp}/world.toml --out {tmp}/x.npz", 1, r"world\.toml: cannot read the scenario file",
    setup=lambda ctx: (ctx.tmp / "world.toml").mkdir() and None)
add("record-toml-not-utf8", "fastslam record {tmp}/bad.toml --out {tmp}/x.npz", 1, r"bad\.toml: cannot read the scenario file .*utf-8",
    setup=files(**{"bad.toml": b"name = '\xff\xfe'\n"}))
add("record-toml-is-a-fifo", "fastslam record {tmp}/pipe.toml --out {tmp}/x.npz", 1, r"pipe\.toml: not a regular file", setup=lambda ctx: os.mkfifo(ctx.tmp / "pipe.toml"))
add("render-toml-too-large", "fastslam render {tmp}/big.toml --out {tmp}/x.png", 1, r"big\.toml: 2000000 bytes; a scenario file has at most 1000000",
    setup=files(**{"big.toml": "#" * 1_999_999 + "\n"}))
add("record-robot-stuck", "fastslam record {tmp}/tiny.toml --out {tmp}/run.npz", 1, r"^fastslam record: the robot is stuck at t = \d",
    setup=tiny_toml(duration=60.0, extra=BLOCKED), needs="pybullet")
add("demo-robot-stuck-over-earlier-run", "fastslam demo --no-progress -M 5 --scenario {tmp}/tiny.toml --out {tmp}/prev", 1, r"^fastslam demo: the robot is stuck",
    setup=both(earlier_demo(), tiny_toml(duration=60.0, extra=BLOCKED)), needs="pybullet")
add("demo-scenario-without-landmarks", "fastslam demo --no-progress --scenario {tmp}/bare.toml --out {tmp}/out", 1, r"scenario 'bare' has no landmarks: FastSLAM has nothing to map",
    setup=files(**{"bare.toml": "[path]\nwaypoints = [[0, 0], [5, 0], [5, 5]]\nclosed = false\n"}))
add("render-renamed-log-as-toml", "fastslam render {tmp}/run.toml --out {tmp}/x.png", 1, r"run\.toml: cannot read the scenario file",
    setup=lambda ctx: shutil.copyfile(ctx.log(), ctx.tmp / "run.toml") and None)

# ================================================================ data sets (1)
DS = "fastslam demo --no-progress -M 5 --no-animation --out {tmp}/out"
add("victoria-empty-measurements", f"{DS} --dataset victoria_park --association ml", 1, r"Victoria Park: .*measurements\.dat has no data lines",
    setup=dataset_copy("victoria_park", _write("measurements.dat", "")), needs="data")
add("mrclam-empty-measurements", f"{DS} --dataset mrclam", 1, r"MR\.CLAM: .*Robot1_Measurement\.dat has no data lines",
    setup=dataset_copy("mrclam", _write("Robot1_Measurement.dat", "# Time [s]  Subject #  range [m]  bearing [rad]\n")), needs="data")
add("victoria-known-association", f"{DS} --dataset victoria_park --data-root {{data}}", 1, r"the victoria_park data set has no landmark ids .*--association ml",
    needs="data", timeout=240)
add("victoria-bad-line", f"{DS} --dataset victoria_park --association ml", 1, r"measurements\.dat, line 7: 'x' is not a number",
    setup=dataset_copy("victoria_park", _replace_line("measurements.dat", 7, "12.5 x 1.0 0.2")), needs="data")
add("victoria-inputs-missing-column", f"{DS} --dataset victoria_park --association ml", 1, r"inputs\.dat, line 3: expected 3 columns, found 2",
    setup=dataset_copy("victoria_park", _replace_line("inputs.dat", 3, "0.05 1.0")), needs="data")
add("victoria-gps-missing", f"{DS} --dataset victoria_park --association ml", 1, r"Victoria Park: missing file .*gps\.dat",
    setup=dataset_copy("victoria_park", lambda f: (f / "gps.dat").unlink()), needs="data")
add("victoria-measurements-is-a-folder", f"{DS} --dataset victoria_park --association ml", 1, r"measurements\.dat is a folder, not a data file",
    setup=dataset_copy("victoria_park", lambda f: ((f / "measurements.dat").unlink(), (f / "measurements.dat").mkdir())), needs="data")
add("victoria-gps-is-a-fifo", f"{DS} --dataset victoria_park --association ml", 1, r"gps\.dat is not a regular file",
    setup=dataset_copy("victoria_park", lambda f: ((f / "gps.dat").unlink(), os.mkfifo(f / "gps.dat"))), needs="data")
add("victoria-binary-measurements", f"{DS} --dataset victoria_park --association ml", 1, r"measurements\.dat, line 1:",
    setup=dataset_copy("victoria_park", _write("measurements.dat", bytes(range(256)) * 4)), needs="data")
add("victoria-inf-in-gps", f"{DS} --dataset victoria_park --association ml", 1, r"gps\.dat, line 2: 'inf' is not a finite number",
    setup=dataset_copy("victoria_park", _replace_line("gps.dat", 2, "0.2 inf 1.0")), needs="data")
add("freiburg-bad-tag", f"{DS} --dataset freiburg", 1, r"sensor_data\.dat, line 12: expected 'ODOMETRY' or 'SENSOR', found 'SENSR'",
    setup=dataset_copy("freiburg", _replace_line("sensor_data.dat", 12, "SENSR 1 2.0 0.1")), needs="data")
add("freiburg-duplicate-landmark", f"{DS} --dataset freiburg", 1, r"world\.dat, line 3: landmark id 1 is listed twice",
    setup=dataset_copy("freiburg", _replace_line("world.dat", 3, "1 5.0 5.0")), needs="data")
add("freiburg-empty-world", f"{DS} --dataset freiburg", 1, r"world\.dat has no data lines", setup=dataset_copy("freiburg", _write("world.dat", "")), needs="data")
add("freiburg-no-sensor-lines", f"{DS} --dataset freiburg", 1, r"the freiburg data set has no observations",
    setup=dataset_copy("freiburg", _edit_lines("sensor_data.dat", lambda t: "".join(ln for ln in t.splitlines(True) if not ln.startswith("SENSOR")))), needs="data")
add("freiburg-ids-match-no-landmark", f"{DS} --dataset freiburg", 1, r"none of the landmark ids observed in the freiburg data set \(1, 2, .*\) is one of its 9 landmarks \(101, 102",
    setup=dataset_copy("freiburg", _edit_lines("world.dat", lambda t: "".join(f"{int(ln.split()[0]) + 100} {ln.split(None, 1)[1]}" for ln in t.splitlines(True) if ln.strip()))),
    needs="data")
add("freiburg-absurd-id", f"{DS} --dataset freiburg", 1, r"sensor_data\.dat, line 2: landmark id '1e308' is not an integer >= 0",
    setup=dataset_copy("freiburg", _replace_line("sensor_data.dat", 2, "SENSOR 1e308 1.0 0.1")), needs="data")
add("freiburg-sensor-before-odometry", f"{DS} --dataset freiburg", 1, r"sensor_data\.dat, line 1: SENSOR line before the first ODOMETRY line",
    setup=dataset_copy("freiburg", _edit_lines("sensor_data.dat", lambda t: "SENSOR 1 1.0 0.0\n" + t)), needs="data")
add("mrclam-barcodes-bad-line", f"{DS} --dataset mrclam", 1, r"Barcodes\.dat, line \d+: expected 2 columns, found 3",
    setup=dataset_copy("mrclam", _edit_lines("Barcodes.dat", lambda t: t + "21 5 9\n")), needs="data")
add("mrclam-barcode-not-an-integer", f"{DS} --dataset mrclam", 1, r"Barcodes\.dat, line 5: subject and barcode numbers must be integers",
    setup=dataset_copy("mrclam", _replace_line("Barcodes.dat", 5, "1 5.5")), needs="data")
add("mrclam-time-goes-back", f"{DS} --dataset mrclam", 1, r"Robot1_Odometry\.dat, line \d+: time 1\.0 is earlier than the previous record's \d",
    setup=dataset_copy("mrclam", _edit_lines("Robot1_Odometry.dat", lambda t: t + "1.0 0.0 0.0\n")), needs="data")
add("mrclam-nan-odometry", f"{DS} --dataset mrclam", 1, r"Robot1_Odometry\.dat, line 10: 'nan' is not a finite number",
    setup=dataset_copy("mrclam", _replace_line("Robot1_Odometry.dat", 10, "1248272272.841 nan 0.0")), needs="data")
add("mrclam-negative-range", f"{DS} --dataset mrclam", 1, r"Robot1_Measurement\.dat, line \d+: negative range -1\.5",
    setup=dataset_copy("mrclam", _edit_lines("Robot1_Measurement.dat", lambda t: "".join(
        ln if i != 20 else " ".join(ln.split()[:2] + ["-1.5"] + ln.split()[3:]) + "\n" for i, ln in enumerate(t.splitlines(True))))), needs="data")
add("mrclam-duplicate-landmark", f"{DS} --dataset mrclam", 1, r"Landmark_Groundtruth\.dat, line \d+: landmark subject 6 is listed twice",
    setup=dataset_copy("mrclam", _edit_lines("Landmark_Groundtruth.dat", lambda t: t + "6 1.0 1.0 0.0 0.0\n")), needs="data")
add("mrclam-only-misreads", f"{DS} --dataset mrclam", 1, r"has no observations",
    setup=dataset_copy("mrclam", _edit_lines("Robot1_Measurement.dat", lambda t: "".join(
        ln if ln.startswith("#") else " ".join([ln.split()[0], "99", *ln.split()[2:]]) + "\n" for ln in t.splitlines(True)))), needs="data")
add("mrclam-dataset-folder-missing", f"{DS} --dataset mrclam --mrclam-dataset 5", 1, r"MR\.CLAM: no data-set folder at .*MRCLAM_Dataset5",
    setup=dataset_copy("mrclam"), needs="data")
add("mrclam-robot-files-missing", f"{DS} --dataset mrclam --robot 2", 1, r"MR\.CLAM: missing file .*Robot2_Odometry\.dat", setup=dataset_copy("mrclam"), needs="data")
add("data-root-missing", f"{DS} --dataset freiburg --data-root {{tmp}}/nowhere", 1, r"no data-set folder at .*nowhere \(given explicitly\)")
add("data-root-empty-folder", f"{DS} --dataset victoria_park --data-root {{tmp}}/empty", 1, r"Victoria Park: no data-set folder at .*empty/victoria_park",
    setup=lambda ctx: (ctx.tmp / "empty").mkdir() and None)
add("data-env-is-a-file", f"{DS} --dataset freiburg", 1, r"FASTSLAM_DATA='.*notes\.txt' is not a folder", setup=files(**{"notes.txt": "x"}),
    env={"FASTSLAM_DATA": "notes.txt"})

# ================================================================ interrupts (130)
SLOW = "fastslam demo --no-progress -M 60000 --no-animation --log {tmp}/run.npz"
add("demo-sigint-fresh-out", f"{SLOW} --out {{tmp}}/out", 130, r"^fastslam demo: interrupted; nothing was written \(.*out was not made\)",
    setup=copy_log(), signal=(3.0, signal.SIGINT))
add("demo-sigterm-fresh-out", f"{SLOW} --out {{tmp}}/new/deeper/out", 130, r"^fastslam demo: interrupted; nothing was written",
    setup=copy_log(), signal=(3.0, signal.SIGTERM))
add("demo-sigint-over-earlier-run", f"{SLOW} --out {{tmp}}/prev", 130, r"^fastslam demo: interrupted; .*prev was left as it was",
    setup=both(copy_log(), earlier_demo()), signal=(3.0, signal.SIGINT))
add("demo-sigterm-force-into-foreign-folder", f"{SLOW} --force --out {{tmp}}/prev", 130, r"interrupted; .*prev was left as it was",
    setup=both(copy_log(), earlier_demo(marker=False)), signal=(3.0, signal.SIGTERM))
add("demo-sigint-while-starting", f"{SLOW} --out {{tmp}}/out", 130, r"interrupted; nothing was written", setup=copy_log(), signal=(0.4, signal.SIGINT))
add("demo-sigint-while-animating", "fastslam demo --no-progress -M 5 --frames 2000 --log {tmp}/long.npz --out {tmp}/prev", 130,
    r"interrupted; .*prev was left as it was", setup=both(long_log(), earlier_demo()), signal=(4.0, signal.SIGINT))
add("demo-sigint-while-recording-over-earlier-run", "fastslam demo --no-progress -M 5 --scenario {tmp}/tiny.toml --out {tmp}/prev", 130,
    r"interrupted; .*prev was left as it was", setup=both(tiny_toml(duration=600.0, loops=""), earlier_demo()), signal=(3.0, signal.SIGINT), needs="pybullet")
add("record-sigint", "fastslam record {tmp}/tiny.toml --out {tmp}/run.npz", 130, r"^fastslam record: interrupted; nothing was written",
    setup=tiny_toml(duration=600.0, loops=""), signal=(3.0, signal.SIGINT), needs="pybullet")
add("record-sigterm-force-over-a-log", "fastslam record {tmp}/tiny.toml --out {tmp}/run.npz --force", 130, r"^fastslam record: interrupted; nothing was written",
    setup=both(copy_log(), tiny_toml(duration=600.0, loops="")), signal=(3.0, signal.SIGTERM), needs="pybullet")
