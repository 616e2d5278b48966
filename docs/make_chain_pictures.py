"""Pictures of the PUS and RSS reference machines: docs/pictures/pus.png and rss.png.

    MUJOCO_GL=egl .venv/bin/python docs/make_chain_pictures.py

Each machine as `python -m mjcf export` writes it, driven by the bench to one pose off
home (the servos settle it; nothing is posed by hand) and drawn from the scene's
overview camera with the joint sites shown. PIL writes the PNG (atomically).
"""

from __future__ import annotations

import io
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common.threads import pin_threads
from bench.sim.chain_real import ChainPlatform
from bench.sim.chain_session import ChainSession
from calib.files.atomic import atomic_path
from calib.mechanism.chains.fk import home_pose
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from mjcf.chain_export import chain_export_texts

PICTURES = Path(__file__).resolve().parent / "pictures"


def picture(chains: PusChains | RssChains, name: str) -> Path:
    """Render `chains` at a pose 2 cm and 0.08 rad off home; returns the PNG's path."""
    session = ChainSession(ChainPlatform.perfect(chains))
    p0, R0 = home_pose(chains)
    R = rotvec_to_matrix(np.array([0.08, -0.05, 0.1])) @ R0
    p = p0 + np.array([0.02, -0.01, 0.02])
    q = session.nominal_commands(p[None], matrix_to_quat(R)[None])
    settled = session.settle(q)
    with tempfile.TemporaryDirectory() as folder:
        for file, text in chain_export_texts(chains.design).items():  # type: ignore[arg-type]
            (Path(folder) / file).write_text(text)
        model = mujoco.MjModel.from_xml_path(str(Path(folder) / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, settled.states[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(model, data)
    options = mujoco.MjvOption()
    options.sitegroup[4] = True
    with mujoco.Renderer(model, 480, 640) as renderer:
        renderer.update_scene(data, camera="overview", scene_option=options)
        pixels = renderer.render()
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG", optimize=True)
    path = PICTURES / f"{name}.png"
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    return path


def main() -> None:
    pin_threads()
    print(picture(PusChains(default_pus_design()), "pus"))
    print(picture(RssChains(rss_design()), "rss"))


if __name__ == "__main__":
    main()
