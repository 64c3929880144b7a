"""The reference orbit a ring flies under its force model: the Keplerian circle, or under
zonal gravity the zonal chief (docs/FIDELITY.md); and the radial stiffness the
Schweighart-Sedwick prediction model takes from that field."""

from __future__ import annotations

import dataclasses

from ringmpc.plant.forces import brahe_constants, mean_radial_pull_s2, zonal_chief_rates
from ringmpc.plant.orbit import ReferenceOrbit


def zonal_reference(ref: ReferenceOrbit, degree: int) -> ReferenceOrbit:
    """``ref`` with the rates of the zonal field of ``degree`` (2..6) set."""
    if ref.inclination_rad == 0.0:  # the equator: the zonal field's exact circular orbit
        rate, raan_rate = zonal_chief_rates(
            ref.radius_m, 0.0, ref.mu_m3_s2, degree, brahe_constants()
        )  # the node means nothing here: the frame turns at the whole rate about the pole
        return dataclasses.replace(ref, zonal_rate_rad_s=rate + raan_rate)
    # scipy's integrator, loaded only for an inclined zonal chief: a scenario is built (by
    # the command line, say) without it (orchestrator/cli/entry.py)
    from ringmpc.plant.chief import zonal_mean_chief

    sma, rate, raan_rate = zonal_mean_chief(ref.radius_m, ref.inclination_rad, ref.mu_m3_s2, degree)
    return dataclasses.replace(
        ref, zonal_rate_rad_s=rate, raan_rate_rad_s=raan_rate, mean_sma_m=sma
    )


def schweighart_sedwick_stiffness_s2(ref: ReferenceOrbit, degree: int) -> float:
    """Schweighart and Sedwick's (5 c^2 - 2) n^2: n the Keplerian rate of R and (n c)^2 the
    zonal field's radial pull averaged over the circle, over R."""
    pull = mean_radial_pull_s2(
        ref.radius_m, ref.inclination_rad, ref.mu_m3_s2, degree, brahe_constants()
    )
    return 5.0 * pull - 2.0 * ref.keplerian_rate_rad_s**2
