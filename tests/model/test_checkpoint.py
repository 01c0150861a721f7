import pytest
import torch

from sttrack.cli import main
from sttrack.errors import InputError
from sttrack.model.checkpoint import load_model, read_checkpoint, save_checkpoint
from sttrack.model.modules import ModelConfig, STTModel


def _model():
    torch.manual_seed(0)
    return STTModel(ModelConfig(d_model=16, heads=2, ff_dim=32, appearance_dim=2))


def test_round_trip(tmp_path):
    model = _model()
    path = tmp_path / "ck.pt"
    save_checkpoint(path, model, {"seed": 3}, {"step": 7})
    loaded, payload = load_model(path)
    assert loaded.config == model.config
    assert payload["train_config"] == {"seed": 3} and payload["training"]["step"] == 7
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert not list(tmp_path.glob(".*tmp"))  # no temporary file left behind


def test_same_checkpoint_same_bytes(tmp_path):
    """Same seed, same bytes: the file does not depend on its name or on the temporary name."""
    model = _model()
    save_checkpoint(tmp_path / "a.pt", model, {"seed": 3}, {"step": 7})
    save_checkpoint(tmp_path / "a2.pt", model, {"seed": 3}, {"step": 7})
    (tmp_path / "sub").mkdir()
    save_checkpoint(tmp_path / "sub" / "a.pt", model, {"seed": 3}, {"step": 7})
    first = (tmp_path / "a.pt").read_bytes()
    assert (tmp_path / "a2.pt").read_bytes() == first
    assert (tmp_path / "sub" / "a.pt").read_bytes() == first


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "other pickle"],
                         ids=["truncated", "random bytes", "empty file", "not an STT checkpoint"])
def test_bad_file_is_one_line_error(tmp_path, damage):
    path = tmp_path / "ck.pt"
    save_checkpoint(path, _model())
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(bytes(range(256)) * 10)
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(InputError) as exc:
        read_checkpoint(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_checkpoint(tmp_path / "nope.pt")


def test_unsafe_pickle_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    path = tmp_path / "evil.pt"
    torch.save({"format": "sttrack-stt", "x": Evil()}, path)
    with pytest.raises(InputError, match="not a readable"):
        read_checkpoint(path)


def test_cli_resume_from_corrupt_checkpoint(tmp_path, tiny_dataset, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x80\x02garbage")
    with pytest.raises(SystemExit) as exc:
        main(["train", "--data", str(tiny_dataset), "--out", str(bad), "--resume"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.pt" in err


def test_strip_training_state(tmp_path):
    from sttrack.model.checkpoint import strip_training_state

    model = _model()
    src, dst = tmp_path / "full.pt", tmp_path / "ship.pt"
    save_checkpoint(src, model, {"seed": 1}, {"step": 3, "blob": torch.zeros(10_000)})
    strip_training_state(src, dst)
    payload = read_checkpoint(dst)
    assert "training" not in payload and payload["train_config"] == {"seed": 1}
    assert dst.stat().st_size < src.stat().st_size
    assert dst.stat().st_mode & 0o044  # readable by others, like any installed file


def _with_frame(path, frame):
    """Rewrites a saved checkpoint as if trained with another reference-frame convention."""
    payload = torch.load(path, weights_only=True)
    if frame is None:
        del payload["reference_frame"]
    else:
        payload["reference_frame"] = frame
    torch.save(payload, path)


def test_checkpoint_records_the_frame_convention(tmp_path):
    from sttrack.model.features import FRAME_CONVENTION

    path = tmp_path / "ck.pt"
    save_checkpoint(path, _model())
    assert read_checkpoint(path)["reference_frame"] == FRAME_CONVENTION == "track-heading-v1"


@pytest.mark.parametrize(("frame", "named"), [(None, "ego-axes"), ("ego-axes", "ego-axes"),
                                              ("world-axes", "world-axes")],
                         ids=["no field: the former ego-axes checkpoints", "ego axes",
                              "unknown convention"])
def test_other_frame_convention_is_refused(tmp_path, frame, named):
    path = tmp_path / "old.pt"
    save_checkpoint(path, _model())
    _with_frame(path, frame)
    with pytest.raises(InputError) as exc:
        load_model(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg
    assert f"'{named}'" in msg and "'track-heading-v1'" in msg


def test_cli_track_with_other_frame_convention(tmp_path, tiny_dataset, capsys):
    path = tmp_path / "old.pt"
    save_checkpoint(path, STTModel(ModelConfig(d_model=16, heads=2, ff_dim=32, appearance_dim=4)))
    _with_frame(path, None)
    with pytest.raises(SystemExit) as exc:
        main(["track", "--data", str(tiny_dataset), "--tracker", "stt", "--checkpoint", str(path),
              "--out", str(tmp_path / "tracks")])
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "old.pt" in err and "ego-axes" in err
    assert not list(tmp_path.glob("tracks/*.parquet"))
