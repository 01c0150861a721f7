import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from sttrack.cli import main
from sttrack.data.io import DatasetFolder
from sttrack.model.checkpoint import load_model, read_checkpoint
from sttrack.model.modules import ModelConfig
from sttrack.training.loop import TrainConfig, split_segments, train
from sttrack.training.samples import SampleConfig
from tests.training.synthetic import labelled_segment

TINY = TrainConfig(
    model=ModelConfig(d_model=32, heads=4, ff_dim=64, tf_layers=1, tdi_layers=1),
    samples=SampleConfig(track_length=4, context_size=6),
    steps=12, batch_size=32, lr=3e-3, warmup_steps=3, val_every=0, checkpoint_every=0,
    threads=1, val_fraction=0.34,
)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = DatasetFolder(tmp_path_factory.mktemp("train") / "data")
    for i in range(3):
        folder.write_segment(labelled_segment(f"s{i}", frames=20, objects=5, seed=1000 + i))
    return folder.root


def _weights(path):
    return read_checkpoint(path)["model"]


def _run(data, out, config, **kw):
    return train(data, out, config, log_dir="", progress=False, cache_dir=out.parent / "cache", **kw)


def test_split_is_deterministic_and_disjoint():
    names = [f"seg{i:03d}" for i in range(50)]
    tr, va = split_segments(names, 0.1)
    assert len(va) == 5 and not set(tr) & set(va) and sorted(tr + va) == names
    assert split_segments(list(reversed(names)), 0.1)[1] == sorted(va, reverse=True)


def test_overfits_tiny_dataset(tmp_path):
    folder = DatasetFolder(tmp_path / "data")
    folder.write_segment(labelled_segment("one", frames=12, objects=3, seed=5, fp_per_frame=0.5,
                                          noise_m=0.02))
    cfg = TINY.replace(steps=400, batch_size=32, lr=3e-3, warmup_steps=20, lr_end_factor=0.05,
                       appearance_dropout=0.0, motion_dropout=0.0, val_fraction=0.0)
    out = tmp_path / "ck.pt"
    _run(folder.root, out, cfg)
    model, _ = load_model(out)
    from sttrack.model.losses import stt_loss
    from sttrack.training.loop import _forward, _to_torch
    from sttrack.training.samples import build_samples, make_batch

    s = build_samples(folder.read_segment("one"), cfg.samples)
    t = _to_torch(make_batch(s, np.arange(len(s))), torch.device("cpu"))
    with torch.no_grad():
        o = _forward(model, t)
        _, parts = stt_loss(o, t["ctx_label"], t["ctx_valid"], t["target_t"], t["target_prev"],
                            cfg.loss)
    assert parts["assoc"].item() < 0.02
    err = (o["state_t"] - t["target_t"]).abs()
    assert err[:, :2].mean().item() < 0.1 and err[:, 2:4].mean().item() < 0.2


def test_deterministic_and_resume_is_exact(data, tmp_path):
    a, b, c = tmp_path / "a.pt", tmp_path / "b.pt", tmp_path / "c.pt"
    _run(data, a, TINY)
    _run(data, b, TINY)
    _run(data, c, TINY, stop_after=5)
    assert read_checkpoint(c)["training"]["step"] == 5
    _run(data, c, TINY, resume=True)
    wa, wb, wc = _weights(a), _weights(b), _weights(c)
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
        assert torch.equal(wa[k], wc[k]), k
    assert read_checkpoint(c)["training"]["step"] == TINY.steps


def test_no_joint_fits_heads_on_frozen_queries(data, tmp_path):
    cfg = TINY.replace(joint=False, steps=12, head_fraction=0.25)
    out = tmp_path / "nj.pt"
    summary = _run(data, out, cfg, stop_after=cfg.assoc_steps)
    assert summary["steps"] == 9
    before = _weights(out)
    _run(data, out, cfg, resume=True)
    after = _weights(out)
    head = ("tsd.", "tdi_state.")
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith(head) for k in changed)
    assert all(any(k.startswith(h) for k in changed) for h in head)


def test_validation_metrics_reported(data, tmp_path):
    # The reported figures, recomputed here from the saved model on the validation segments,
    # one sample at a time: right = the best context detection is the own one with p > 0.5, or
    # no detection has p > 0.5 when the own one is not in the context.
    from sttrack.training.loop import _forward, _to_torch
    from sttrack.training.samples import build_samples, make_batch

    out = tmp_path / "v.pt"
    summary = _run(data, out, TINY)
    model, _ = load_model(out)
    folder = DatasetFolder(data)
    _, val_names = split_segments(folder.segment_names(), TINY.val_fraction)
    assert val_names
    right = total = 0
    vel_errors = []
    for name in val_names:
        s = build_samples(folder.read_segment(name), TINY.samples)
        t = _to_torch(make_batch(s, np.arange(len(s))), torch.device("cpu"))
        with torch.no_grad():
            o = _forward(model, t)
        prob = torch.sigmoid(o["logits"]).numpy()
        labels = t["ctx_label"].numpy()
        for p, lab in zip(prob, labels, strict=True):
            if lab.max() > 0:
                right += int(np.argmax(p) == np.argmax(lab) and p.max() > 0.5)
            else:
                right += int(p.max() <= 0.5)
            total += 1
        err = np.linalg.norm((o["state_t"] - t["target_t"]).numpy()[:, 2:4], axis=1)
        vel_errors += err[np.isfinite(err)].tolist()
    val = summary["val"]
    assert val["assoc_accuracy"] == pytest.approx(right / total, abs=1e-6)
    assert val["vel_err_mps"] == pytest.approx(np.mean(vel_errors), rel=1e-5)
    assert 0.0 < right / total < 1.0  # a 12-step model: neither all right nor all wrong
    # without embeddings the same model gives other figures
    assert summary["val_no_appearance"]["assoc"] != pytest.approx(val["assoc"], rel=1e-6)
    assert summary["samples_per_s"] > 0


def test_track_length_is_saved(data, tmp_path):
    cfg = TINY.replace(samples=TINY.samples.replace(track_length=3), steps=2)
    _run(data, tmp_path / "t3.pt", cfg)
    model, payload = load_model(tmp_path / "t3.pt")
    assert model.config.track_length == 3 and model.config.appearance_dim == 4
    assert TrainConfig.from_dict(payload["train_config"]).samples.track_length == 3


def test_ddp_two_processes_match_single_process(data, tmp_path):
    cfg = TINY.replace(steps=4, val_fraction=0.0)
    single = tmp_path / "single.pt"
    _run(data, single, cfg)
    toml = tmp_path / "cfg.toml"
    toml.write_text("steps = 4\nbatch_size = 32\nlr = 0.003\nwarmup_steps = 3\nval_every = 0\n"
                    "checkpoint_every = 0\nthreads = 1\nval_fraction = 0.0\n"
                    "[model]\nd_model = 32\nheads = 4\nff_dim = 64\ntf_layers = 1\ntdi_layers = 1\n"
                    "[samples]\ntrack_length = 4\ncontext_size = 6\n")
    ddp = tmp_path / "ddp.pt"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
         "--master_port", str(29500 + os.getpid() % 1000), "-m", "sttrack.cli", "train",
         "--data", str(data), "--out", str(ddp), "--config", str(toml),
         "--cache-dir", str(tmp_path / "cache"), "--log-dir", str(tmp_path / "tb")],
        capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ws, wd = _weights(single), _weights(ddp)
    d = cfg.model.d_model
    for k in ws:
        a, b = ws[k], wd[k]
        if k.endswith("in_proj_bias"):
            # The attention key bias has an identically zero gradient (softmax is shift
            # invariant); Adam turns float noise there into lr-sized steps, so skip that slice.
            a, b = torch.cat([a[:d], a[2 * d:]]), torch.cat([b[:d], b[2 * d:]])
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=k)
    assert any(not torch.equal(ws[k], _weights_init(cfg)[k]) for k in ws)


def _weights_init(cfg):
    from sttrack.model.modules import STTModel

    torch.manual_seed(cfg.seed)
    return STTModel(cfg.model.replace(track_length=4, context_size=6, appearance_dim=4)).state_dict()


def test_cli_train_and_errors(data, tmp_path, capsys):
    toml = tmp_path / "c.toml"
    toml.write_text("batch_size = 16\nwarmup_steps = 1\nthreads = 1\n[model]\nd_model = 16\n"
                    "heads = 2\nff_dim = 16\ntf_layers = 1\n")
    out = tmp_path / "cli.pt"
    main(["train", "--data", str(data), "--out", str(out), "--steps", "2", "--config", str(toml),
          "--track-length", "5", "--summary", str(tmp_path / "s.json"), "--log-dir",
          str(tmp_path / "tb")])
    assert json.loads((tmp_path / "s.json").read_text())["steps"] == 2
    assert load_model(out)[0].config.track_length == 5
    assert list((tmp_path / "tb").iterdir())  # TensorBoard event file
    capsys.readouterr()
    for args, needle in [
        (["--out", str(out)], "exists"),
        (["--out", str(tmp_path / "x.pt"), "--config", str(tmp_path / "none.toml")], "not found"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(["train", "--data", str(data), *args])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err
    bad = tmp_path / "bad.toml"
    bad.write_text("stepz = 3\n")
    with pytest.raises(SystemExit):
        main(["train", "--data", str(data), "--out", str(tmp_path / "y.pt"), "--config", str(bad)])
    assert "stepz" in capsys.readouterr().err
