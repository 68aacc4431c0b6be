"""VAE training refuses a weight that is not a finite number before it trains (it left NaN weights in ONNX files)."""

from pathlib import Path

import pytest

from mirror_imitation.cli import main
from mirror_imitation.posture.vae import VAEConfig


@pytest.mark.parametrize(("field", "value"), [("kl_weight", float("nan")), ("cycle_weight", float("inf"))])
def test_a_weight_that_is_not_finite_is_refused(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"vae.{field} must be a finite number"):
        VAEConfig(**{field: value})


@pytest.mark.parametrize("flag", ["--kl-weight", "--cycle-weight", "--noise-std", "--lr"])
def test_train_vae_with_nan_is_one_error_line_and_writes_nothing(
    flag: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "vae"
    assert main(["train-vae", flag, "nan", "--out", str(out)]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and flag in errors[0] and "finite" in errors[0]
    assert not out.exists()
