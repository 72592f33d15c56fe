"""The parity fixtures the C++ plugin tests read hold load_expert's own outputs."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train import fixtures  # noqa: E402
from omnid_train.export import load_expert  # noqa: E402
from omnid_train.safetensors_format import load_file  # noqa: E402

torch.set_num_threads(1)


@pytest.mark.parametrize("modality", ["state", "rgb", "pointcloud"])
def test_parity_file_matches_the_reloaded_expert(tmp_path, modality):
    fixtures.main(["--out", str(tmp_path), "--modality", modality])
    ref = load_file(os.path.join(tmp_path, "parity.safetensors"))
    model = load_expert(str(tmp_path))
    obs = {k[len("obs."):]: v for k, v in ref.items() if k.startswith("obs.")}
    with torch.no_grad():
        cond = model.encode(obs)
        eps = model.predict(ref["x_t"], ref["t"], ref["cond"])
    assert torch.equal(cond, ref["cond"]) and torch.equal(eps, ref["eps"])
    assert ref["eps"].abs().max() > 0.01  # the network is not degenerate
