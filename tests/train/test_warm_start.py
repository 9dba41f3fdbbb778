"""Warm start (``evla-train --init-from``): the adapter started from a trained image-only
policy acts exactly as that policy at step 0 (its fusion starts at zero), the Event stage then
moves only the adapter's own weights, and sources that do not fit are refused by name."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("lerobot")

from evla_sim.policies.evla.configuration_evla import STATE_KEY
from evla_sim.policies.evla.processor_evla import make_evla_pre_post_processors, save_evla_checkpoint
from evla_sim.train.cli import main
from evla_sim.train.export import export_policy
from evla_sim.train.warm_start import WarmStartError, warm_start
from tests.policies.test_cnn_encoder import batch_for, make, tiny

pytestmark = pytest.mark.usefixtures("one_torch_thread")

STATS = {k: {"mean": torch.zeros(6), "std": torch.ones(6)} for k in (STATE_KEY, "action")}


def saved(tmp_path, config, seed=1, name="source"):
    policy = make(config, seed=seed)
    with torch.no_grad():  # a trained policy's weights are not the initial ones: perturb them all
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    pre, post = make_evla_pre_post_processors(config, STATS)
    save_evla_checkpoint(tmp_path / name, policy, pre, post)
    return policy, tmp_path / name


def test_an_adapter_from_an_image_only_policy_acts_as_that_policy(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the record names a source inside the working directory relatively
    image_only, source = saved(tmp_path, tiny("image"))
    adapter = make(tiny("adapter"), seed=7)
    record = warm_start(adapter, source)
    batch = batch_for(adapter.config)
    want = image_only.predict_action_chunk(
        {k: v for k, v in batch.items() if k in image_only.config.image_keys or k == STATE_KEY}
    )
    assert torch.equal(adapter.predict_action_chunk(batch), want)
    assert record["source"] == "source" and record["loaded_tensors"] == len(image_only.state_dict())
    assert record["new_parameters"] == sum(p.numel() for _, p in adapter.model.encoder.adapter_named_parameters())


def test_a_float16_export_loads_into_the_float32_policy(tmp_path):
    _, source = saved(tmp_path, tiny("image"))
    export_policy(source, tmp_path / "export", {"steps": 1})
    adapter = make(tiny("adapter"))
    warm_start(adapter, tmp_path / "export")
    assert all(p.dtype == torch.float32 for p in adapter.parameters())


def test_the_event_stage_from_a_warm_start_moves_only_the_adapter(tmp_path):
    _, source = saved(tmp_path, tiny("image"))
    adapter = make(tiny("adapter", train_stage="events"))
    warm_start(adapter, source)
    before = {k: v.clone() for k, v in adapter.state_dict().items()}
    adapter.train()
    opt = torch.optim.AdamW(adapter.get_optim_params(), lr=1e-2)
    loss, _ = adapter.forward(batch_for(adapter.config))
    loss.backward()
    opt.step()
    own = {f"model.encoder.{n}" for n, _ in adapter.model.encoder.adapter_named_parameters()}
    changed = {k for k, v in adapter.state_dict().items() if not torch.equal(v, before[k])}
    assert changed and changed <= own


@pytest.mark.parametrize(
    "source_config, target_config, message",
    [
        (tiny("image", token_dim=8), tiny("adapter"), "shapes differ"),
        (tiny("image", encoder="vit", vit_dim=16, vit_depth=1, vit_heads=2, patch_size=8), tiny("adapter"), "lacks"),
        (tiny("adapter"), tiny("image"), "tensors the new policy lacks"),
    ],
)
def test_a_source_that_does_not_fit_is_refused_by_name(tmp_path, source_config, target_config, message):
    _, source = saved(tmp_path, source_config)
    with pytest.raises(WarmStartError, match=message):
        warm_start(make(target_config), source)


def test_the_cli_checks_init_from_before_any_work(tmp_path, capsys):
    data = tmp_path / "no-dataset"
    assert main(["--dataset", str(data), "--out", str(tmp_path / "run"), "--init-from", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "--init-from" in err and str(tmp_path / "nope") in err and "holds no model.safetensors" in err
    assert not (tmp_path / "run").exists()
    _, source = saved(tmp_path, tiny("image"))
    assert main(["--dataset", str(data), "--out", str(tmp_path / "run"), "--resume", "--init-from", str(source)]) == 2
    assert "--init-from starts a fresh run" in capsys.readouterr().err


def test_an_exported_checkpoint_with_one_flipped_bit_is_refused_by_name(tmp_path):
    from evla_sim.policies.evla.processor_evla import load_evla_checkpoint

    _, source = saved(tmp_path, tiny("image"))
    export = export_policy(source, tmp_path / "export", {"steps": 1})
    load_evla_checkpoint(export)  # intact: loads
    weights = export / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-3] ^= 0x01  # one bit of the last tensor's data
    weights.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"model.safetensors is not the file its training.json names"):
        load_evla_checkpoint(export)
    from evla_sim.policies.lerobot_checkpoint import load_lerobot_checkpoint

    with pytest.raises(ValueError, match="damaged or were replaced"):  # any LeRobot type's loader checks too
        load_lerobot_checkpoint(export)
    with pytest.raises(WarmStartError, match="damaged or were replaced"):
        warm_start(make(tiny("adapter")), export)
