"""The reference PUS and RSS machines and how their parameters are compared.

One place for what `bench run` and `bench sweep` on a chain machine share: the nominal
chains of an architecture, theta in a chart centred at another chain set's unit vectors
(errors between two chain sets of one kind), and the unit group of each parameter.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design

Array = NDArray[np.float64]
Chains = PusChains | RssChains
# Parameter groups of the tables: (label, unit, factor), by the name's form (group_of).
GROUPS = (("lengths", "mm", 1e3), ("directions and angles", "mrad", 1e3), ("scales", "ppm", 1e6))


def nominal_chains(architecture: str, model: int) -> Chains:
    """The reference machine of `architecture` ("PUS" or "RSS") with `model` identified."""
    if architecture == "PUS":
        return PusChains(default_pus_design(), model)
    if architecture == "RSS":
        return RssChains(rss_design(), model)
    raise InputError(f"--architecture: expected ups, pus or rss, got {architecture!r}")


def group_of(name: str) -> int:
    """The GROUPS index of a chain parameter by its name: 0 lengths [m], 1 directions and
    angles [rad] (tangent coordinates t1, t2 and crank offsets phi0), 2 drive scales [-]."""
    if name.startswith("s_"):
        return 2
    return 1 if name.endswith(("t1", "t2")) or name.startswith("phi0") else 0


def in_chart(chains: ChainSet, reference: Chains) -> Array:
    """theta (model,) of `chains` with unit vectors in the chart centred at `reference`'s."""
    if isinstance(chains, PusChains) and isinstance(reference, PusChains):
        return chains.theta_in_chart(reference)
    if isinstance(chains, RssChains) and isinstance(reference, RssChains):
        return chains.theta_in_chart(reference)
    raise InputError(f"{chains.architecture} chains compared with {reference.architecture}")


def as_chains(chains: ChainSet) -> Chains:
    """`chains` as the PUS or RSS set it is; InputError for another kind (UPS)."""
    if isinstance(chains, PusChains | RssChains):
        return chains
    raise InputError(f"not a PUS or RSS chain set: {chains.architecture}")
