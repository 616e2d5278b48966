"""MJCF texts (hexapod.xml, scene.xml) of a PUS or RSS machine, as mjcf.export for UPS."""

from __future__ import annotations

from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import RssDesign
from mjcf.chain_builder import build_chain_spec, drawing_design
from mjcf.options import ModelOptions
from mjcf.scene import MODEL_FILE, scene_text
from mjcf.sizes import design_size
from mjcf.style import tidy

SCENE_FILE = "scene.xml"


def _comments(chains: PusChains | RssChains) -> dict[str, str]:
    """Where the numbers come from, keyed by the element they precede (mjcf.style.tidy)."""
    if isinstance(chains, PusChains):
        legs = (
            "Leg i: a carriage at the rail origin b_i on the actuated slide along the rail "
            "direction e_i (qpos: travel s_i q_i), carrying the rod on a U joint (u1, u2); "
            "the rod's top site, l_i along it, meets platform joint a_i."
        )
        drives = "Position servos on the slides (gear 1/s_i, gains s_i^2: mjcf.builder's legs)."
    else:
        legs = (
            "Leg i: a crank at the motor centre b_i (z the motor axis w_i, x the crank "
            "reference u_i) on the actuated hinge (qpos: motor angle q_i), carrying at its "
            "tip r_i (cos phi0_i, sin phi0_i, 0) the rod on a damped ball joint; the rod's "
            "top site, l_i along it, meets platform joint a_i."
        )
        drives = "Position servos on the motor hinges, armature drive_armature r_i^2."
    return {
        "": (
            f"A 6-{chains.architecture} machine made by `python -m mjcf export` "
            "(mjcf.chain_builder) from a design; numbers read back within 1e-15 of their scale."
        ),
        "worldbody/body": legs,
        "equality": "Site-form connects close the six loops (rod top to platform joint a_i).",
        "actuator": drives,
        "sensor": (
            "legi_encoder: actuator length = q_i (m for slides, rad for motors); tracker, "
            "gap and platform sensors as mjcf.builder's."
        ),
    }


def chain_model_xml(chains: PusChains | RssChains, options: ModelOptions | None = None) -> str:
    """The MJCF text of the machine's model, with comments."""
    spec = build_chain_spec(chains, options)
    spec.compiler.savecompiled = False
    spec.compiler.savecanonical = False
    return tidy(spec.to_xml(), design_size(drawing_design(chains)), _comments(chains))


def chain_export_texts(
    design: PusDesign | RssDesign, options: ModelOptions | None = None
) -> dict[str, str]:
    """The two files' texts by name (the design checked by building it); writes nothing.

    The machine's kinematics do not depend on the parameter model (a PUS design's drive
    scales are built into its slides either way).
    """
    chains = PusChains(design) if isinstance(design, PusDesign) else RssChains(design)
    return {
        MODEL_FILE: chain_model_xml(chains, options),
        SCENE_FILE: scene_text(drawing_design(chains)),
    }
