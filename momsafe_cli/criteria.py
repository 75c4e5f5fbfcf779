"""Injury criterion: energy → momentum (docs/model.md §2; paper §I).

::

    L_index = 2 E_index / v_c                           [N*s]

with E_index [J] given directly or from an ISO/TS 15066 body region,

    E = (f_t F_max)² / (2 k)                            [J]  (F_max [N], k [N/m])

f_t = 2 for transient contact and 1 for quasi-static (clamping) contact.  Since 2E/v = μv for
E = ½ μ v², the conversion is consistent with the body model's reduced mass.

:data:`ISO_TS_15066_BODY_MODEL` is the body model of ISO/TS 15066:2016 Tables A.2/A.3 as widely
reproduced (F_max [N], k [N/mm], m_H [kg]).  Transient contact with the skull/forehead and the
face is not permissible: :func:`region_energy` refuses with that reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from momsafe_cli.errors import ParameterError, quote
from momsafe_cli.ranges import check_range

#: Default contact velocity v_c [m/s] (the experiment's 250 mm/s).
DEFAULT_VELOCITY = 0.25

#: Transient factor f_t by contact type [-].
TRANSIENT_FACTOR = {"transient": 2.0, "quasi-static": 1.0}


@dataclass(frozen=True)
class BodyRegion:
    """One body region of the ISO/TS 15066 body model.

    Parameters
    ----------
    name : str
        Region key.
    f_max : float
        Quasi-static force limit F_max [N].
    k : float
        Effective spring constant [N/mm].
    m_h : float
        Effective mass of the body region [kg].
    transient_permissible : bool
        Whether transient contact is allowed at all.
    """

    name: str
    f_max: float
    k: float
    m_h: float
    transient_permissible: bool = True


#: ISO/TS 15066:2016 Tables A.2/A.3 as widely reproduced (docs/model.md §2).
ISO_TS_15066_BODY_MODEL = {r.name: r for r in (
    BodyRegion("skull_forehead", 130.0, 150.0, 4.4, transient_permissible=False),
    BodyRegion("face", 65.0, 75.0, 4.4, transient_permissible=False),
    BodyRegion("neck", 150.0, 50.0, 1.2),
    BodyRegion("back_shoulders", 210.0, 35.0, 40.0),
    BodyRegion("chest", 140.0, 25.0, 40.0),
    BodyRegion("abdomen", 110.0, 10.0, 40.0),
    BodyRegion("pelvis", 180.0, 25.0, 40.0),
    BodyRegion("upper_arm_elbow", 150.0, 30.0, 3.0),
    BodyRegion("lower_arm_wrist", 160.0, 40.0, 2.0),
    BodyRegion("hand_finger", 140.0, 75.0, 0.6),
    BodyRegion("thigh_knee", 220.0, 50.0, 75.0),
    BodyRegion("lower_leg", 130.0, 60.0, 75.0),
)}


def get_region(name: str) -> BodyRegion:
    """Look a region up; an unknown name lists the valid ones."""
    try:
        return ISO_TS_15066_BODY_MODEL[name]
    except KeyError:
        raise ParameterError(f"unknown body region {quote(name)}; valid regions: "
                             f"{', '.join(ISO_TS_15066_BODY_MODEL)}") from None


def region_energy(region: str, contact: str = "transient") -> float:
    """Energy limit E = (f_t F_max)² / (2k) of a body region [J].

    Parameters
    ----------
    region : str
        Key of :data:`ISO_TS_15066_BODY_MODEL`.
    contact : {"transient", "quasi-static"}
        Contact type (f_t = 2 or 1) [-].

    Returns
    -------
    float
        E_index [J].
    """
    r = get_region(region)
    if contact not in TRANSIENT_FACTOR:
        raise ParameterError(f"contact must be one of {list(TRANSIENT_FACTOR)}, "
                             f"got {quote(contact)}")
    if contact == "transient" and not r.transient_permissible:
        raise ParameterError(f"transient contact with {region} is not permissible "
                             "(ISO/TS 15066); no energy limit exists")
    f = TRANSIENT_FACTOR[contact] * r.f_max           # [N]
    k = r.k * 1000.0                                   # [N/m]
    return f * f / (2.0 * k)


def momentum_index(energy: float, velocity: float = DEFAULT_VELOCITY) -> float:
    """L_index = 2 E_index / v_c [N*s].

    Parameters
    ----------
    energy : float
        E_index [J], > 0.
    velocity : float
        Contact velocity v_c [m/s], > 0.
    """
    if not (isinstance(energy, (int, float)) and math.isfinite(energy) and energy > 0):
        raise ParameterError(f"energy must be a finite number > 0 [J], got {quote(energy)}")
    if not (isinstance(velocity, (int, float)) and math.isfinite(velocity) and velocity > 0):
        raise ParameterError("velocity v_c must be a finite number > 0 [m/s], "
                             f"got {quote(velocity)}")
    return 2.0 * energy / velocity


def criteria(energy: float | None = None, region: str | None = None,
             contact: str = "transient", velocity: float = DEFAULT_VELOCITY) -> dict:
    """E_index, v_c and L_index with their source (the ``momsafe criteria --json`` record).

    Exactly one of ``energy`` [J] or ``region`` must be given.

    Returns
    -------
    dict
        ``{"E_index_J", "v_c_m_s", "L_index_Ns", "source"}``.
    """
    if (energy is None) == (region is None):
        raise ParameterError("give exactly one of an energy [J] or a body region")
    if region is not None:
        e = region_energy(region, contact)
        source = (f"ISO/TS 15066 body model: {region}, {contact} "
                  f"(f_t = {TRANSIENT_FACTOR[contact]:g})")
    else:
        assert energy is not None
        e = float(energy)
        source = "energy given"
    return {"E_index_J": e, "v_c_m_s": float(velocity),
            "L_index_Ns": momentum_index(e, velocity), "source": source}


#: The ways a criterion can be given (one at a time), in the pipeline file's spelling.
CRITERION_KINDS = ("l_index_Ns", "energy_J", "body_region")


def criterion_inputs(*, l_index=None, energy: float | None = None, body_region: str | None = None,
                     contact: str = "transient", velocity: float = DEFAULT_VELOCITY) -> dict:
    """The criterion's inputs in one form (the pipeline file's ``[criteria]`` table).

    Parameters
    ----------
    l_index : float or (float, float), optional
        Momentum limit given directly, per axis [N*s].
    energy : float, optional
        Energy limit E_index [J].
    body_region : str, optional
        ISO/TS 15066 body region (E = (f_t F_max)² / (2k)).
    contact : {"transient", "quasi-static"}
        Contact type for ``body_region``.
    velocity : float
        Contact velocity v_c [m/s].

    Exactly one of ``l_index``, ``energy`` and ``body_region`` must be given.
    """
    given = [name for name, v in zip(CRITERION_KINDS, (l_index, energy, body_region))
             if v is not None]
    if len(given) != 1:
        raise ParameterError("give exactly one of an L_index [N*s], an energy [J] or a body "
                             f"region{f' (got {len(given)})' if given else ''}")
    inputs: dict = {"velocity_m_s": float(velocity), "contact": contact}
    if l_index is not None:
        values = [float(v) for v in (l_index if isinstance(l_index, (list, tuple))
                                     else [l_index])]
        inputs["l_index_Ns"] = values * 2 if len(values) == 1 else values
    elif energy is not None:
        inputs["energy_J"] = float(energy)
    else:
        inputs["body_region"] = body_region
    return inputs


def criterion_record(inputs: dict) -> dict:
    """E_index, v_c, L_index and their source from :func:`criterion_inputs`' form.

    ``L_index_Ns`` is a list [x, y] when given directly, else one number (2 E / v_c).
    """
    v = check_range("velocity", inputs["velocity_m_s"])
    if "l_index_Ns" in inputs:
        li = [float(x) for x in inputs["l_index_Ns"]]
        if len(li) != 2 or not all(math.isfinite(x) and x > 0 for x in li):
            raise ParameterError(f"L_index must be one or two finite numbers > 0 [N*s], got {li}")
        for x in li:
            check_range("l_index", x)
        return {"E_index_J": None, "v_c_m_s": v, "L_index_Ns": li,
                "source": "L_index given directly"}
    if "energy_J" in inputs:
        return criteria(energy=inputs["energy_J"], velocity=v)
    return criteria(region=inputs["body_region"], contact=inputs.get("contact", "transient"),
                    velocity=v)


def l_index_at(record: dict, velocity: float) -> tuple[float, float]:
    """L_index per axis [N*s] of a criterion record at contact velocity ``velocity`` [m/s].

    An energy criterion gives 2 E_index / v_c at that velocity (docs/model.md §2); a momentum given
    directly does not depend on it.
    """
    if record.get("E_index_J") is not None:
        value = momentum_index(record["E_index_J"], velocity)
        return (value, value)
    li = record["L_index_Ns"]
    if isinstance(li, (list, tuple)):
        return (float(li[0]), float(li[1]))
    return (float(li), float(li))
