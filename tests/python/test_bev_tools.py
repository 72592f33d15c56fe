"""omnid_train.bev_views (a BEV expert served with fewer cameras) and omnid_train.bev_attention
(the attention picture): the subset expert computes what the trained one computes when the dropped
views see nothing, and neither tool accepts what it cannot do."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train import bev_attention, bev_views, synth  # noqa: E402
from omnid_train.export import input_specs, load_expert, save_expert  # noqa: E402
from omnid_train.fixtures import look_at, reference_inputs, small_expert  # noqa: E402


@pytest.fixture(scope="module")
def bev_dir(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("bev") / "bev")
    save_expert(small_expert("bev", seed=3), d)
    return d


def blind(obs, cams, batch, steps):
    """obs with the views in `cams` looking up, away from every anchor."""
    out = dict(obs)
    for c in cams:
        cam = out[f"{c}_camera"].clone()
        cam[..., 4:] = look_at((0.0, 0.0, 0.6), target=(0.0, 0.0, 2.0), up=(1.0, 0.0, 0.0)).reshape(16).float()
        out[f"{c}_camera"] = cam
    return out


@pytest.mark.parametrize("cameras", [["front"], ["front", "side"], ["wrist", "front"]])
def test_subset_equals_the_trained_expert_with_the_other_views_blind(bev_dir, tmp_path, cameras):
    out = str(tmp_path / "sub")
    assert bev_views.main([bev_dir, out, "--cameras", ",".join(cameras)]) == 0
    full, sub = load_expert(bev_dir), load_expert(out)
    assert sub.cfg.cameras == cameras
    assert [s["name"] for s in input_specs(sub.cfg)][:2 * len(cameras)] == \
        [n for c in cameras for n in (f"{c}_rgb", f"{c}_camera")]
    obs = reference_inputs(full, batch=3, seed=5)
    dropped = [c for c in full.cfg.cameras if c not in cameras]
    sub_obs = {k: v for k, v in obs.items() if not any(k.startswith(c + "_") for c in dropped)}
    with torch.no_grad():
        got = sub.encode(sub_obs)
        blinded = full.encode(blind(obs, dropped, 3, full.cfg.n_obs_steps))
        seeing = full.encode(obs)
    assert (got - blinded).abs().max().item() < 1e-5
    # The dropped views mattered to the trained expert: the check is not vacuous.
    assert (got - seeing).abs().max().item() > 1e-3


def test_a_wrong_slice_is_caught(bev_dir):
    full = load_expert(bev_dir)
    sub = bev_views.subset_expert(full, ["front"])
    sub.load_state_dict(bev_views.subset_state_dict(full.state_dict(), full.cfg, [1]))  # side's rows as front's
    assert bev_views.check_equivalent(full, sub) > 1e-4
    assert bev_views.check_equivalent(full, bev_views.subset_expert(full, ["front"])) < 1e-5


@pytest.mark.parametrize("cameras", ["top", "front,front", ""])
def test_unknown_or_repeated_cameras_are_refused(bev_dir, tmp_path, cameras, capsys):
    assert bev_views.main([bev_dir, str(tmp_path / "x"), "--cameras", cameras]) == 2
    assert "--cameras" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x")


def test_a_non_bev_expert_is_refused(tmp_path, capsys):
    d = str(tmp_path / "rgb")
    save_expert(small_expert("rgb"), d)
    assert bev_views.main([d, str(tmp_path / "x"), "--cameras", "front"]) == 2
    assert "only a bev expert" in capsys.readouterr().err


def test_attention_picture_on_synthetic_demos(bev_dir, tmp_path, capsys):
    data = str(tmp_path / "synth.hdf5")
    synth.write(data, demos=1, seed=0)
    png = str(tmp_path / "att.png")
    assert bev_attention.main([bev_dir, data, "--frame", "5", "--png", png, "--target-key", "object"]) == 0
    out = capsys.readouterr().out
    assert "its attention by view: front" in out and os.path.getsize(png) > 10000
    shares = [float(x.split()[-2]) for x in out.split("by view: ")[1].splitlines()[0].split(", ")]
    assert len(shares) == 3 and abs(sum(shares) - 100) <= 2
    assert bev_attention.main([bev_dir, data, "--frame", "999", "--png", png, "--target-key", "object"]) == 2
    assert bev_attention.main([bev_dir, data, "--png", png]) == 2  # synth has no cube_pos
