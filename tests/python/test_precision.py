"""omnid_train.precision: a BF16 twin of an expert folder points at the same weights."""
import os
import sys

import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "training"))

from omnid_train.precision import main  # noqa: E402

SOURCE = os.path.join(ROOT, "config", "models", "lift_pc_cm")


@pytest.mark.skipif(not os.path.exists(SOURCE), reason="no shipped lift_pc_cm")
def test_the_twin_keeps_every_key_and_reads_the_sources_weights(tmp_path):
    out = tmp_path / "twin"
    assert main(["--expert", SOURCE, "--out", str(out)]) == 0
    src = yaml.safe_load(open(os.path.join(SOURCE, "expert.yaml")))
    twin = yaml.safe_load(open(out / "expert.yaml"))
    assert twin.pop("precision") == "bf16"
    weights = twin.pop("weights")
    assert os.path.samefile(out / weights, os.path.join(SOURCE, src.pop("weights", "weights.safetensors")))
    assert twin == src
    assert sorted(os.listdir(out)) == ["expert.yaml"]  # no copy of the weights


def test_the_twin_refuses_a_folder_already_in_bf16_and_other_plugins(tmp_path):
    bf16 = tmp_path / "e"
    bf16.mkdir()
    (bf16 / "expert.yaml").write_text("plugin: dp_native\nprecision: bf16\n")
    with pytest.raises(SystemExit, match="already precision: bf16"):
        main(["--expert", str(bf16)])
    (bf16 / "expert.yaml").write_text("plugin: torchscript\n")
    with pytest.raises(SystemExit, match="only dp_native"):
        main(["--expert", str(bf16)])
