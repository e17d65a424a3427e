"""The log format (sim.log): round trip, overwrite protection, clear errors on bad files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from sim.log import SCHEMA_VERSION, UNKNOWN_ID, LidarScans, Log, LogError, load_log, make_log, save_log


def small_log(with_scans: bool = True) -> Log:
    rng = np.random.default_rng(0)
    T = 20
    obs_step = np.sort(rng.integers(0, T, 45))
    scans = None
    if with_scans:
        scans = LidarScans(
            step=np.arange(0, T, 5, dtype=np.int64),
            angles=np.linspace(-np.pi, np.pi, 8, endpoint=False),
            ranges=np.where(rng.random((4, 8)) < 0.2, np.inf, rng.uniform(0.5, 10, (4, 8))).astype(np.float32),
            hit_id=rng.integers(-3, 5, (4, 8)).astype(np.int32),
            max_range=20.0,
            min_range=0.1,
            sigma=0.02,
        )
    u = np.column_stack([rng.normal(0, 0.05, T), rng.uniform(0, 0.1, T), rng.normal(0, 0.05, T)])
    u[0] = 0
    return make_log(
        source="test",
        t=np.arange(T) * 0.1,
        u=u,
        initial_pose=[1.0, 2.0, 0.5],
        obs_step=obs_step,
        obs_z=np.column_stack([rng.uniform(0, 10, 45), rng.uniform(-1, 1, 45)]),
        obs_id=rng.integers(-1, 5, 45),
        alpha=[0.1, 0.01, 0.01, 0.1],
        Q=np.diag([0.01, 0.001]),
        truth=np.cumsum(rng.normal(0, 0.1, (T, 3)), axis=0),
        landmark_id=np.arange(5),
        landmark_xy=rng.uniform(-5, 5, (5, 2)),
        max_range=12.0,
        fov=np.pi,
        scans=scans,
        world={"walls": [[0, 0, 1, 1]], "boxes": [], "landmark_radius": 0.15},
        meta={"scenario": "test", "seed": 3, "nested": {"a": [1, 2]}},
    )


def assert_logs_equal(a: Log, b: Log) -> None:
    for name in ("t", "u", "initial_pose", "truth", "obs_index", "obs_z", "obs_id", "landmark_id", "landmark_xy", "alpha", "Q"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.source == b.source and a.max_range == b.max_range and a.fov == b.fov
    assert a.world == b.world and a.meta == b.meta
    assert (a.scans is None) == (b.scans is None)
    if a.scans is not None:
        for name in ("step", "angles", "ranges", "hit_id"):
            np.testing.assert_array_equal(getattr(a.scans, name), getattr(b.scans, name), err_msg=name)
        assert (a.scans.max_range, a.scans.min_range, a.scans.sigma) == (b.scans.max_range, b.scans.min_range, b.scans.sigma)


@pytest.mark.parametrize("with_scans", [True, False])
def test_save_load_round_trip(tmp_path: Path, with_scans: bool) -> None:
    log = small_log(with_scans)
    path = save_log(log, tmp_path / "run.npz")
    back = load_log(path)
    assert_logs_equal(log, back)
    assert back.scans is None or back.scans.ranges.dtype == np.float32


def test_save_appends_suffix_and_infinite_max_range(tmp_path: Path) -> None:
    from dataclasses import replace

    log = replace(small_log(), max_range=float("inf"))
    path = save_log(log, tmp_path / "run")
    assert path.name == "run.npz" and path.exists()
    assert load_log(path).max_range == float("inf")
    assert not list(tmp_path.glob("*.part"))


def test_save_refuses_to_overwrite(tmp_path: Path) -> None:
    log = small_log()
    path = save_log(log, tmp_path / "run.npz")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="exists"):
        save_log(log, path)
    assert path.read_bytes() == before
    save_log(log.head(5), path, overwrite=True)
    assert load_log(path).n_steps == 5


def test_head_keeps_a_consistent_prefix() -> None:
    log = small_log()
    h = log.head(8)
    assert h.n_steps == 8
    assert h.n_observations == log.obs_index[8]
    assert np.all(h.scans.step < 8)
    np.testing.assert_array_equal(h.obs_z, log.obs_z[: log.obs_index[8]])
    with pytest.raises(ValueError):
        log.head(0)


def test_select_observations_keeps_each_step_its_own() -> None:
    log = small_log()
    keep = log.obs_id != UNKNOWN_ID
    c = log.select_observations(keep)
    assert c.n_steps == log.n_steps and c.n_observations == int(keep.sum()) < log.n_observations
    assert np.all(c.obs_id != UNKNOWN_ID)
    for k in range(log.n_steps):  # every step keeps exactly its own kept observations, in order
        z, ids = log.observations(k)
        zc, idc = c.observations(k)
        np.testing.assert_array_equal(zc, z[ids != UNKNOWN_ID])
        np.testing.assert_array_equal(idc, ids[ids != UNKNOWN_ID])
    np.testing.assert_array_equal(c.u, log.u)
    assert log.select_observations(np.zeros(log.n_observations, bool)).obs_index.tolist() == [0] * (log.n_steps + 1)
    with pytest.raises(ValueError, match="bool array"):
        log.select_observations(np.arange(log.n_observations))
    with pytest.raises(ValueError, match="bool array"):
        log.select_observations(keep[:-1])


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        load_log(tmp_path / "nothing.npz")


def test_truncated_file(tmp_path: Path) -> None:
    path = save_log(small_log(), tmp_path / "run.npz")
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 30, 100):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(data[:cut])
        with pytest.raises(LogError, match="truncated or corrupt|not a fastslam-kit log"):
            load_log(bad)


def test_random_bytes_file(tmp_path: Path) -> None:
    bad = tmp_path / "noise.npz"
    bad.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(LogError, match="noise.npz"):
        load_log(bad)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(LogError):
        load_log(empty)


def test_foreign_npz(tmp_path: Path) -> None:
    bad = tmp_path / "foreign.npz"
    np.savez(bad, x=np.arange(3), y=np.ones((2, 2)))
    with pytest.raises(LogError, match="not a fastslam-kit log"):
        load_log(bad)


def _rewrite(path: Path, out: Path, *, header: dict | None = None, **arrays: np.ndarray) -> Path:
    with np.load(path, allow_pickle=False) as npz:
        data = {k: npz[k] for k in npz.files}
    if header is not None:
        h = json.loads(data["__header__"].tobytes().decode())
        h.update(header)
        data["__header__"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    data.update(arrays)
    np.savez_compressed(out, **data)
    return out


def test_wrong_schema_version(tmp_path: Path) -> None:
    path = save_log(small_log(), tmp_path / "run.npz")
    bad = _rewrite(path, tmp_path / "v99.npz", header={"version": SCHEMA_VERSION + 98})
    with pytest.raises(LogError, match="version 99"):
        load_log(bad)
    other = _rewrite(path, tmp_path / "other.npz", header={"schema": "someone-else/log"})
    with pytest.raises(LogError, match="not a fastslam-kit log"):
        load_log(other)


def test_inconsistent_obs_index_in_a_file(tmp_path: Path) -> None:
    log = small_log()
    path = save_log(log, tmp_path / "run.npz")
    idx = log.obs_index.copy()
    idx[-1] += 3  # claims more observations than stored
    bad = _rewrite(path, tmp_path / "idx.npz", obs_index=idx)
    with pytest.raises(LogError, match="obs_index"):
        load_log(bad)
    idx = log.obs_index.copy()
    idx[5], idx[6] = idx[6] + 1, idx[5]  # decreasing
    bad = _rewrite(path, tmp_path / "idx2.npz", obs_index=idx)
    with pytest.raises(LogError, match="obs_index"):
        load_log(bad)


def test_inconsistent_structures_are_refused() -> None:
    from dataclasses import replace

    log = small_log()
    with pytest.raises(LogError, match="obs_index"):
        replace(log, obs_index=log.obs_index[:-1])
    with pytest.raises(LogError, match="obs_step"):
        make_log(source="x", t=[0, 1], u=np.zeros((2, 3)), initial_pose=np.zeros(3), obs_step=[1, 0],
                 obs_z=np.ones((2, 2)), obs_id=[0, 0], alpha=np.zeros(4), Q=np.eye(2))
    with pytest.raises(LogError, match="Q"):
        replace(log, Q=np.diag([1.0, -1.0]))
    with pytest.raises(LogError, match="scan steps"):
        replace(log, scans=replace(log.scans, step=log.scans.step[::-1].copy()))


def test_header_with_a_missing_field(tmp_path: Path) -> None:
    path = save_log(small_log(), tmp_path / "run.npz")
    with np.load(path, allow_pickle=False) as npz:
        data = {k: npz[k] for k in npz.files if k != "obs_z"}
    bad = tmp_path / "nofield.npz"
    np.savez(bad, **data)
    with pytest.raises(LogError, match="obs_z"):
        load_log(bad)
    assert os.path.getsize(bad) > 0


def test_files_of_another_kind_are_named_for_what_they_are(tmp_path: Path) -> None:
    text = tmp_path / "notes.npz"
    text.write_text("my notes\n")
    with pytest.raises(LogError, match="it is a text file, not an .npz archive"):
        load_log(text)
    npy = tmp_path / "one.npy"
    np.save(npy, np.arange(3))
    with pytest.raises(LogError, match=r"single NumPy array \(.npy\)"):
        load_log(npy)
    with pytest.raises(LogError, match="is a folder"):
        load_log(tmp_path)


def test_absurd_declared_sizes_are_refused_before_reading(tmp_path: Path) -> None:
    import struct
    import zipfile

    path = save_log(small_log(), tmp_path / "run.npz")
    with np.load(path, allow_pickle=False) as npz:
        data = {k: npz[k] for k in npz.files}
    text = repr({"descr": "<f8", "fortran_order": False, "shape": (25_000_000, 2)}).encode()
    text += b" " * (64 - (10 + len(text) + 1) % 64) + b"\n"
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w") as zf:
        for k, v in data.items():
            if k != "landmark_xy":
                with zf.open(k + ".npy", "w") as f:
                    np.lib.format.write_array(f, v)
        zf.writestr("landmark_xy.npy", b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text)
    assert bomb.stat().st_size < 100_000
    with pytest.raises(LogError, match="declares 25000000 landmarks; a log may hold at most 100000"):
        load_log(bomb)


def test_implausible_values_are_refused() -> None:
    from dataclasses import replace

    log = small_log()
    with pytest.raises(LogError, match="absurd values"):
        replace(log, u=log.u + 1e9)
    with pytest.raises(LogError, match="observation ids"):
        replace(log, obs_id=log.obs_id - 5)
    with pytest.raises(LogError, match="world 'walls'"):
        replace(log, world={"walls": [[0, 1]]})


def _scans_without_truth(log: Log, *, intensity: bool) -> Log:
    from dataclasses import replace

    s = log.scans
    level = np.where(np.isfinite(s.ranges), np.random.default_rng(5).uniform(0.1, 250.0, s.ranges.shape), 0.0).astype(np.float32)
    return replace(log, scans=replace(s, hit_id=None, intensity=level if intensity else None))


@pytest.mark.parametrize("intensity", [True, False])
def test_scans_without_hit_truth_and_with_intensity_round_trip(tmp_path: Path, intensity: bool) -> None:
    log = _scans_without_truth(small_log(), intensity=intensity)
    back = load_log(save_log(log, tmp_path / "real.npz"))
    assert back.scans.hit_id is None
    if intensity:
        assert back.scans.intensity.dtype == np.float32
        np.testing.assert_array_equal(back.scans.intensity, log.scans.intensity)
    else:
        assert back.scans.intensity is None
    np.testing.assert_array_equal(back.scans.ranges, log.scans.ranges)
    h = back.head(8).scans  # slicing keeps the per-beam arrays together
    assert h.hit_id is None and h.ranges.shape[0] == int(np.sum(log.scans.step < 8))
    assert (h.intensity is None) != intensity and (h.intensity is None or h.intensity.shape == h.ranges.shape)


def test_logs_with_hit_truth_and_no_intensity_are_written_as_before(tmp_path: Path) -> None:
    """The optional scan arrays leave the files of simulated logs as they were: same arrays, same header."""
    path = save_log(small_log(), tmp_path / "sim.npz")
    with np.load(path, allow_pickle=False) as npz:
        names = set(npz.files)
        header = json.loads(npz["__header__"].tobytes().decode())
    assert {n for n in names if n.startswith("scans.")} == {"scans.step", "scans.angles", "scans.ranges", "scans.hit_id"}
    assert list(header["scans"]) == ["max_range", "min_range", "sigma"]
    both = _scans_without_truth(small_log(), intensity=True)
    with np.load(save_log(both, tmp_path / "real.npz"), allow_pickle=False) as npz:
        assert "scans.hit_id" not in npz.files and "scans.intensity" in npz.files
        assert json.loads(npz["__header__"].tobytes().decode())["scans"] == {"max_range": 20.0, "min_range": 0.1, "sigma": 0.02,
                                                                            "hit_id": False, "intensity": True}


def test_an_old_log_without_the_optional_header_keys_still_loads(tmp_path: Path) -> None:
    path = save_log(small_log(), tmp_path / "run.npz")
    old = _rewrite(path, tmp_path / "old.npz", header={"scans": {"max_range": 20.0, "min_range": 0.1, "sigma": 0.02}})
    back = load_log(old)
    np.testing.assert_array_equal(back.scans.hit_id, small_log().scans.hit_id)
    assert back.scans.intensity is None


def test_bad_optional_scan_arrays_are_refused(tmp_path: Path) -> None:
    from dataclasses import replace

    log = small_log()
    s = log.scans
    with pytest.raises(LogError, match=r"'scans.intensity' has shape \(4, 7\), expected \(4, 8\)"):
        replace(log, scans=replace(s, intensity=np.ones((4, 7), np.float32)))
    with pytest.raises(LogError, match="scan intensities must be finite and non-negative"):
        replace(log, scans=replace(s, intensity=np.full((4, 8), -1.0, np.float32)))
    with pytest.raises(LogError, match="scan intensities must be finite"):
        replace(log, scans=replace(s, intensity=np.full((4, 8), np.nan, np.float32)))
    with pytest.raises(LogError, match=r"'scans.intensity' must hold floats"):
        replace(log, scans=replace(s, intensity=np.ones((4, 8), np.int32)))
    with pytest.raises(LogError, match=r"'scans.hit_id' has shape"):
        replace(log, scans=replace(s, hit_id=s.hit_id[:, :3]))
    path = save_log(log, tmp_path / "run.npz")
    lying = _rewrite(path, tmp_path / "lying.npz", header={"scans": {"max_range": 20.0, "min_range": 0.1, "sigma": 0.02, "intensity": True}})
    with pytest.raises(LogError, match="lying.npz: the lidar scans lack the fields intensity"):
        load_log(lying)
    odd = _rewrite(path, tmp_path / "odd.npz", header={"scans": {"max_range": 20.0, "min_range": 0.1, "sigma": 0.02, "hit_id": "yes"}})
    with pytest.raises(LogError, match="scans 'hit_id' must be true or false"):
        load_log(odd)
