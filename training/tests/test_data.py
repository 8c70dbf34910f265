"""Dataset reader (malformed files give clear errors naming the file) and keyframe hints."""

import numpy as np
import pytest

from dip_train.data import DatasetError, keyframe_hints, load_dataset, make_synthetic, save_dataset


@pytest.fixture()
def good(tmp_path):
    p = str(tmp_path / "good.npz")
    save_dataset(p, make_synthetic(6, seed=2))
    return p


def _rewrite(tmp_path, good, **changes):
    z = dict(np.load(good))
    for k, v in changes.items():
        if v is None:
            del z[k]
        else:
            z[k] = v
    p = str(tmp_path / "bad.npz")
    np.savez(p, **z)
    return p


def test_valid_dataset_loads_with_its_arrays(good):
    ds = load_dataset(good)
    assert ds.poses.shape == (6, 160, 69) and ds.joints.shape == (6, 160, 22, 3)
    assert len(ds.indices(0)) > 0


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(joints=None), "missing arrays \\['joints'\\]"),
        (dict(action=np.zeros(6, np.int64)), "'action' has dtype int64"),
        (dict(poses=np.zeros((6, 150, 69), np.float32)), "'poses' has shape"),
        (dict(std=np.zeros(69, np.float32)), "'std' must be > 0"),
        (dict(action=np.full(6, 3, np.int32)), "'action' values outside"),
        (dict(split=np.full(6, 2, np.int8)), "no training clips"),
    ],
)
def test_malformed_dataset_is_rejected_naming_the_file(tmp_path, good, change, message):
    p = _rewrite(tmp_path, good, **change)
    with pytest.raises(DatasetError, match=message) as e:
        load_dataset(p)
    assert "bad.npz" in str(e.value)


def test_non_finite_poses_are_rejected(tmp_path, good):
    poses = np.load(good)["poses"].copy()
    poses[1, 5, 3] = np.nan
    with pytest.raises(DatasetError, match="non-finite"):
        load_dataset(_rewrite(tmp_path, good, poses=poses))


def test_truncated_and_non_npz_files_are_rejected(tmp_path, good):
    data = open(good, "rb").read()
    t = tmp_path / "trunc.npz"
    t.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="trunc.npz"):
        load_dataset(str(t))
    n = tmp_path / "text.npz"
    n.write_text("not a zip")
    with pytest.raises(DatasetError, match="text.npz"):
        load_dataset(str(n))
    with pytest.raises(DatasetError, match="absent.npz"):
        load_dataset(str(tmp_path / "absent.npz"))


def test_keyframe_hints_give_own_joints_where_masked_and_zero_elsewhere():
    rng = np.random.default_rng(0)
    joints = rng.standard_normal((32, 160, 22, 3)).astype(np.float32)
    hint, mask = keyframe_hints(rng, joints)
    assert hint.shape == joints.shape and mask.shape == (32, 160, 22)
    m = mask.astype(bool)
    np.testing.assert_array_equal(hint[m], joints[m])
    assert np.all(hint[~m] == 0)
    per_clip = m.reshape(32, -1).sum(1)
    assert per_clip.min() == 0 or per_clip.min() >= 1
    assert per_clip.max() <= 5 + 10  # keyframes + pelvis history
    assert (per_clip > 0).mean() > 0.5
