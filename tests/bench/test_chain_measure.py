"""`bench measure` on PUS and RSS machines: its files, their errors, and that noise-free
bench data determine every chain parameter (a Gauss-Newton solve in the test itself)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from calib.files.chain_json import read_chain_design, write_chain_design
from calib.mechanism.chains.interface import ChainSet, dense_jacobian
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import read_csv


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)
    return code, out.getvalue(), err.getvalue()


def _gauss_newton(chains: ChainSet, p: np.ndarray, R: np.ndarray, q: np.ndarray) -> ChainSet:
    for _ in range(8):
        r = chains.residuals(p, R, q).reshape(-1)
        J = dense_jacobian(chains, p, R, q).reshape(r.size, -1)
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        chains = chains.with_theta(chains.to_theta() + step)
    return chains


@pytest.mark.parametrize(("kind", "model"), [("pus", 60), ("rss", 66)])
def test_noise_free_bench_data_give_back_every_parameter(
    kind: str, model: int, tmp_path: Path
) -> None:
    """The DESIGN bar (1e-9 m, and rad) on every parameter, from the files alone."""
    code, out, err = _run("measure", "--architecture", kind, "--out", str(tmp_path / "m.csv"),
                          "--poses", "40", "--seed", "4", "--noise-pos", "0", "--noise-rot", "0",
                          "--scale-error", "1e-3")  # fmt: skip
    assert code == 0, err
    assert out.split() == [str(tmp_path / f) for f in
                           ("m.csv", "m.meta.json", "m.nominal.json", "m.truth.json")]  # fmt: skip
    m = read_csv(tmp_path / "m.csv")
    assert m.metadata["architecture"] == kind.upper()
    nominal = chains_of(read_chain_design(tmp_path / "m.nominal.json"), model)
    true = chains_of(read_chain_design(tmp_path / "m.truth.json"), model)
    R = quat_to_matrix(m.quaternions)
    start = np.abs(nominal.residuals(m.positions, R, m.encoders)).max()
    assert start > 1e-4  # the hidden errors are seen in the data
    found = _gauss_newton(nominal, m.positions, R, m.encoders)
    error = found.theta_in_chart(true) - true.to_theta()  # type: ignore[attr-defined]
    assert np.abs(error).max() <= 1e-9, dict(zip(true.parameter_names(), error, strict=True))


def test_design_of_another_architecture_is_refused(tmp_path: Path) -> None:
    write_chain_design(default_pus_design(), tmp_path / "pus.json")
    design = str(tmp_path / "pus.json")
    code, out, err = _run("measure", "--architecture", "rss", "--design", design,
                          "--out", str(tmp_path / "m.csv"))  # fmt: skip
    assert code == 2 and out == ""
    assert (
        err
        == f"error: --design {tmp_path / 'pus.json'}: is not a RSS geometry (--architecture RSS)\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pus.json"]


def test_missing_folder_is_named_before_any_work(tmp_path: Path) -> None:
    code, _, err = _run("measure", "--architecture", "pus", "--out", str(tmp_path / "no" / "m.csv"))
    assert code == 2
    assert err.startswith(f"error: --out {tmp_path / 'no' / 'm.csv'}: folder ")
