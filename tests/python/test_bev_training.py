"""The BEV encoder's fused sampling kernel (training/omnid_train/csrc/bev_sample.cc) against
grid_sample, and the training options issue 36 added (--freeze-backbone, --export-every)."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train import bev_kernels, synth  # noqa: E402
from omnid_train.bev import deformable_sample, deformable_sample_reference  # noqa: E402
from omnid_train.export import load_expert  # noqa: E402
from omnid_train.train import main  # noqa: E402

torch.set_num_threads(1)
COMMON = ["--threads", "1", "--no-progress", "--eval-samples", "0"]


@pytest.fixture(scope="module")
def kernel():
    if not bev_kernels.available():
        pytest.fail("the fused BEV kernel did not build (a C++ compiler with OpenMP is a dependency)")
    return bev_kernels


def inputs(n=3, v=3, heads=2, dh=4, hf=7, wf=9, nq=5, a=2, p=2, seed=0, exact=False):
    g = torch.Generator().manual_seed(seed)
    value = torch.randn(n, v, heads * dh, hf, wf, generator=g, requires_grad=True)
    # Locations from well outside to well inside the map.
    loc = torch.rand(n, nq, heads, v, a, p, 2, generator=g) * 1.6 - 0.3
    if exact:  # on a pixel centre and on the map's edges, where the gradient has a kink
        loc[0, 0, 0, 0, 0, 0] = torch.tensor([0.5 / wf, 0.5 / hf])
        loc[0, 1, 0, 0, 0, 0] = torch.tensor([0.0, 1.0])
        loc[0, 2, 0, 0, 0, 0] = torch.tensor([1.0, 0.0])
    loc.requires_grad_()
    w = torch.rand(n, nq, heads, v, a, p, generator=g)
    w[1, :, :, 1] = 0.0  # a view that sees nothing
    w.requires_grad_()
    return value, loc, w, heads


def test_forward_and_every_gradient_equal_grid_sample(kernel):
    value, loc, w, heads = inputs()
    gout = torch.randn(value.shape[0], loc.shape[1], heads, value.shape[2] // heads)
    outs = []
    for f in (deformable_sample_reference, deformable_sample):
        o = f(value, loc, w, heads)
        outs.append((o,) + torch.autograd.grad(o, (value, loc, w), gout))
    for name, ref, got in zip(("out", "d value", "d loc", "d w"), outs[0], outs[1]):
        assert got.shape == ref.shape, name
        scale = ref.abs().max().item()
        assert (got - ref).abs().max().item() <= 1e-5 * max(1.0, scale), name


def test_pixel_centres_and_map_edges_read_as_grid_sample(kernel):
    value, loc, w, heads = inputs(exact=True)
    with torch.no_grad():
        ref = deformable_sample_reference(value, loc, w, heads)
        got = deformable_sample(value, loc, w, heads)
    assert (got - ref).abs().max().item() <= 1e-5 * max(1.0, ref.abs().max().item())


def test_far_and_non_finite_locations_read_zero(kernel):
    value, loc, w, heads = inputs(seed=9)
    with torch.no_grad():
        loc2 = loc.clone()
        loc2[0, 0, 0, 0, 0, 0] = torch.tensor([1e30, 0.5])
        loc2[0, 0, 0, 0, 0, 1] = torch.tensor([float("nan"), 0.5])
        loc2[0, 0, 0, 0, 1, 0] = torch.tensor([0.5, -1e30])
        got = deformable_sample(value, loc2, w, heads)
        w2 = w.clone()
        w2[0, 0, 0, 0, 0, 0] = w2[0, 0, 0, 0, 0, 1] = w2[0, 0, 0, 0, 1, 0] = 0.0
        ref = deformable_sample_reference(value, loc2.nan_to_num(0.0), w2, heads)
    assert torch.isfinite(got).all()
    assert (got - ref).abs().max().item() <= 1e-5 * max(1.0, ref.abs().max().item())


def test_the_kernel_is_what_runs_and_the_fallback_matches(kernel, monkeypatch):
    value, loc, w, heads = inputs(seed=3)
    calls = []
    real = bev_kernels.forward
    monkeypatch.setattr(bev_kernels, "forward", lambda *args: (calls.append(1), real(*args)))
    fused = deformable_sample(value, loc, w, heads)
    assert calls == [1]
    monkeypatch.setattr(bev_kernels, "available", lambda: False)
    fallback = deformable_sample(value, loc, w, heads)
    assert calls == [1]
    assert torch.allclose(fused, fallback, atol=1e-5)


def test_a_moved_sample_changes_the_output(kernel):
    """The kernel reads the map where it is told: one point moved by a pixel changes its query's
    output and no other."""
    value, loc, w, heads = inputs(seed=5)
    with torch.no_grad():
        before = deformable_sample(value, loc, w, heads)
        loc2 = loc.clone()
        loc2[2, 3, 1, 0, 1, 1, 0] += 1.0 / value.shape[-1]
        after = deformable_sample(value, loc2, w, heads)
    diff = (after - before).abs().amax(dim=-1)
    assert diff[2, 3, 1] > 0
    diff[2, 3, 1] = 0
    assert diff.max() == 0


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("bevdata") / "demos.hdf5"
    synth.write(str(path), demos=3, seed=1)
    return str(path)


BEV_SMALL = ["--modality", "bev", "--batch-size", "4", "--lr", "1e-3"]


def test_freeze_backbone_trains_everything_but_the_backbone(demos, tmp_path):
    src = str(tmp_path / "src")
    main(["--data", demos, "--out", src, "--steps", "2"] + BEV_SMALL + COMMON)
    out = str(tmp_path / "frozen")
    main(["--data", demos, "--init-from", src, "--freeze-backbone", "--out", out, "--steps", "4",
          "--batch-size", "4", "--lr", "1e-2", "--ema-power", "10"] + COMMON)
    a, b = load_expert(src).state_dict(), load_expert(out).state_dict()
    backbone = [k for k in a if ".bev.backbone." in k]
    assert backbone
    for k in backbone:
        assert torch.equal(a[k], b[k]), k
    moved = [k for k in a if ".bev.blocks." in k and not torch.equal(a[k], b[k])]
    assert moved


def test_freeze_backbone_is_refused_without_an_image_backbone(demos, tmp_path):
    with pytest.raises(SystemExit, match="no image backbone"):
        main(["--data", demos, "--modality", "state", "--freeze-backbone", "--out", str(tmp_path / "s"),
              "--steps", "2"] + COMMON)


def test_export_every_writes_servable_experts_along_the_way(demos, tmp_path):
    out = str(tmp_path / "curve")
    main(["--data", demos, "--out", out, "--steps", "5", "--export-every", "2"] + BEV_SMALL + COMMON)
    assert sorted(d for d in os.listdir(out) if d.startswith("at_")) == ["at_2", "at_4"]
    m = load_expert(os.path.join(out, "at_4"))
    assert m.cfg.modality == "bev"


def test_the_profile_cuts_the_step_without_changing_its_gradients(demos, tmp_path):
    """omnid_train.bev_profile times each stage alone; its cut step must compute the same gradients
    as the uncut one, or its table would time another computation."""
    from omnid_train.bev_profile import Segmented
    from omnid_train.dataset import SequenceDataset
    import numpy as np
    src = str(tmp_path / "src")
    main(["--data", demos, "--out", src, "--steps", "1"] + BEV_SMALL + COMMON)
    model = load_expert(src)
    model.train()
    ds = SequenceDataset(demos, model.cfg)
    obs, act = ds.batch(np.arange(3), np.random.default_rng(0))
    grads = []
    for cut in (False, True):
        model.zero_grad()
        g = torch.Generator().manual_seed(7)
        if cut:
            seg = Segmented(model)
            loss = seg.step(obs, act, g)
            assert {"backbone (bwd)", "block 1 cross-attention (bwd)", "denoiser + loss (fwd)"} <= set(seg.times)
        else:
            loss = model.loss(obs, act, g)
            loss.backward()
        grads.append({k: p.grad.clone() for k, p in model.named_parameters() if p.grad is not None})
    assert grads[0].keys() == grads[1].keys() and len(grads[0]) == len(list(model.parameters()))
    for k in grads[0]:
        assert torch.allclose(grads[0][k], grads[1][k], rtol=1e-4, atol=1e-6), k


def test_the_curve_reads_every_export_in_step_order(demos, tmp_path):
    from omnid_train.curve import batch_size, exports
    import pathlib
    out = str(tmp_path / "run")
    main(["--data", demos, "--out", out, "--steps", "5", "--export-every", "2"] + BEV_SMALL + COMMON)
    got = exports(pathlib.Path(out))
    assert [s for s, _ in got] == [2, 4, 5]
    assert got[-1][1] == pathlib.Path(out) and got[0][1].name == "at_2"
    assert batch_size(got[0][1]) == 4


def test_the_curves_policy_names_the_sampler_its_family_needs():
    """A flow or EDM expert's policy must say its sampler (the server refuses DDIM for them)."""
    import yaml
    from omnid_train.curve import sampler_yaml
    assert yaml.safe_load(sampler_yaml("flow:3"))["sampler"] == {"kind": "flow", "steps": 3}
    assert yaml.safe_load(sampler_yaml("edm:10:heun"))["sampler"] == {"kind": "edm", "steps": 10, "method": "heun"}
    assert yaml.safe_load(sampler_yaml("ddim"))["sampler"] == {"kind": "ddim"}
