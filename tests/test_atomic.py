"""Cache and result files written by several processes or threads at once (`beings eval --workers 2` on a cold
cache: both workers fit the vocabulary and describe the prior's views, then write the same entries)."""

import threading

import numpy as np
import pytest

from beings_warp.atomic import private_sibling, replace_from, write_text


def test_each_thread_writes_its_own_sibling(tmp_path):
    target = tmp_path / "vlad-0123.npy"
    names = {}
    alive = threading.Barrier(4)  # all four running at once (a finished thread's ident may be reused)

    def record(k):
        names[k] = private_sibling(target, ".part.npy")
        alive.wait()

    threads = [threading.Thread(target=record, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    mine = private_sibling(target, ".part.npy")
    assert len(set(names.values()) | {mine}) == 5 and mine == private_sibling(target, ".part.npy")
    assert all(p.parent == tmp_path and p.name.startswith(".vlad-0123.npy.") and p.name.endswith(".part.npy") for p in names.values())


def test_concurrent_writers_of_one_entry_leave_a_whole_file(tmp_path):
    """Eight threads save different arrays to one path, twenty times each: no writer fails, and the file
    holds one writer's whole array (the failure this guards: two writers sharing one temporary name, the
    second's rename finding it gone)."""
    target = tmp_path / "descriptors.npy"
    arrays = [np.full((64, 128), k, np.float32) for k in range(8)]
    errors = []
    start = threading.Barrier(len(arrays))

    def writer(a):
        start.wait()
        try:
            for _ in range(20):
                tmp = private_sibling(target, ".part.npy")
                np.save(tmp, a)
                replace_from(tmp, target)
        except Exception as exc:  # noqa: BLE001 - collected for the assertion
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(a,)) for a in arrays]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    got = np.load(target)
    assert got.shape == (64, 128) and np.unique(got).size == 1 and 0 <= got[0, 0] < 8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["descriptors.npy"]  # no siblings left behind


def test_a_failed_move_removes_the_sibling(tmp_path):
    target = tmp_path / "entry"
    (target / "inside").mkdir(parents=True)  # a non-empty directory where the file should go
    tmp = private_sibling(target)
    tmp.write_text("x")
    with pytest.raises(OSError):
        replace_from(tmp, target)
    assert not tmp.exists()


def test_write_text_replaces_the_file_whole_and_leaves_no_sibling(tmp_path):
    target = tmp_path / "record.json"
    target.write_text("old")
    text = "".join(chr(65 + int(i)) for i in np.random.default_rng().integers(0, 26, 5000))
    assert write_text(target, text) == target
    assert target.read_text() == text and [p.name for p in tmp_path.iterdir()] == ["record.json"]


def test_save_depth_mm_keeps_millimetres_in_16_bits(tmp_path):
    import cv2

    from beings_warp.render.images import save_depth_mm

    rng = np.random.default_rng()
    depth = rng.uniform(0.0, 70.0, (12, 16))  # past 65.535 m: clipped
    depth[0, 0] = np.nan  # no surface: 0
    path = save_depth_mm(tmp_path / "d" / "depth.png", depth)
    got = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    want = np.clip(np.round(np.nan_to_num(depth) * 1000.0), 0, 65535)
    assert got.dtype == np.uint16 and np.array_equal(got.astype(np.float64), want)
    assert not [p for p in path.parent.iterdir() if p != path]  # no part file left
    with pytest.raises(ValueError, match="needs one of .png, .tif, .tiff, not .jpg"):
        save_depth_mm(tmp_path / "depth.jpg", depth)
