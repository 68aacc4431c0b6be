"""torch is imported with OpenMP threads that wait passively, unless the user chose a policy."""

import os
import subprocess
import sys

import pytest

from mirror_imitation.torchload import WAIT_POLICY, require_torch

PROBE = (
    "import os; from mirror_imitation.torchload import require_torch; "
    "t = require_torch('x'); print(os.environ.get('OMP_WAIT_POLICY'), t.__name__)"
)


@pytest.mark.parametrize(("given", "kept"), [(None, WAIT_POLICY), ("ACTIVE", "ACTIVE")])
def test_the_wait_policy_is_set_before_torch_starts_unless_given(given: str | None, kept: str) -> None:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if given is not None:
        env["OMP_WAIT_POLICY"] = given
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [kept, "torch"]


def test_no_torch_is_one_line_naming_what_needs_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(ModuleNotFoundError, match="^training X needs PyTorch$"):
        require_torch("training X needs PyTorch")
