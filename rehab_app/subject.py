"""Anthropometric subject model: height, mass and sex → arm segment parameters.

Two published tables are available (see ``docs``/README for the full citation):

``winter`` (default)
    Winter, *Biomechanics and Motor Control of Human Movement*, table 4.1 (Dempster's
    cadaver data), unisex. Upper arm: 0.028 of body mass, centre of mass at 0.436 of its
    length from the shoulder, radius of gyration about the centre of mass 0.322 of its
    length. Forearm and hand as one segment: 0.022 of body mass, centre of mass at 0.682
    and radius of gyration 0.468 *of forearm length* from the elbow.

``de_leva``
    de Leva (1996), adjustments to Zatsiorsky–Seluyanov's parameters, sex-specific.
    Forearm and hand are two segments there; with the wrist fixed they are combined
    into one rigid body here (parallel-axis theorem). de Leva's hand centre of mass is
    given along the wrist–third-metacarpal (MET3) length, taken as the table's mean
    fraction of stature (86.2 mm of 1741 mm, male; 78.0 mm of 1735 mm, female).

Segment lengths, unless measured ones are given (``upper_arm_length_m``,
``forearm_length_m``: a patient's record), come from Winter's figure 4.1 for both
tables: upper arm 0.186 H,
forearm 0.146 H, hand 0.108 H (wrist to fingertip, used for drawing only).

All quantities are SI: metres, kilograms, kg·m². Inertias are about the segment's
centre of mass and the medio-lateral (flexion/extension) axis.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Sex = Literal["female", "male"]
Anthropometry = Literal["winter", "de_leva"]

# Segment lengths as fractions of height (Winter, fig. 4.1).
UPPER_ARM_LENGTH_FRACTION = 0.186
FOREARM_LENGTH_FRACTION = 0.146
HAND_LENGTH_FRACTION = 0.108

HEIGHT_RANGE_M = (1.40, 2.10)
MASS_RANGE_KG = (35.0, 150.0)
UPPER_ARM_RANGE_M = (0.20, 0.45)
FOREARM_RANGE_M = (0.15, 0.40)
"""Measured segment lengths accepted (adults, joint centre to joint centre)."""


@dataclasses.dataclass(frozen=True)
class _SegmentFractions:
    mass: float  # fraction of body mass
    com: float  # fraction of the reference length, from the proximal joint
    r_gyr: float  # radius of gyration about the CoM, fraction of the reference length


# Winter (Dempster), unisex. The forearm+hand fractions refer to the forearm length.
_WINTER_UPPER_ARM = _SegmentFractions(mass=0.028, com=0.436, r_gyr=0.322)
_WINTER_FOREARM_HAND = _SegmentFractions(mass=0.022, com=0.682, r_gyr=0.468)

# de Leva (1996), transverse (flexion/extension) radii of gyration.
_DE_LEVA: dict[Sex, dict[str, _SegmentFractions]] = {
    "female": {
        "upper_arm": _SegmentFractions(mass=0.0255, com=0.5754, r_gyr=0.260),
        "forearm": _SegmentFractions(mass=0.0138, com=0.4559, r_gyr=0.257),
        "hand": _SegmentFractions(mass=0.0056, com=0.7474, r_gyr=0.454),
    },
    "male": {
        "upper_arm": _SegmentFractions(mass=0.0271, com=0.5772, r_gyr=0.269),
        "forearm": _SegmentFractions(mass=0.0162, com=0.4574, r_gyr=0.265),
        "hand": _SegmentFractions(mass=0.0061, com=0.7900, r_gyr=0.513),
    },
}
_DE_LEVA_MET3_FRACTION: dict[Sex, float] = {"female": 78.0 / 1735.0, "male": 86.2 / 1741.0}


@dataclasses.dataclass(frozen=True)
class Segment:
    """Inertial parameters of one rigid arm segment.

    Attributes:
        length_m: Joint-to-joint length (for the distal segment, the forearm length;
            the hand is drawn beyond it).
        mass_kg: Segment mass.
        com_m: Centre of mass distance from the proximal joint, along the segment.
        inertia_kgm2: Moment of inertia about the centre of mass, flexion/extension axis.
        radius_m: Radius of the cylinder used to draw the segment (visual only).
    """

    length_m: float
    mass_kg: float
    com_m: float
    inertia_kgm2: float
    radius_m: float


@dataclasses.dataclass(frozen=True)
class ArmSegments:
    """The two segments of the sagittal arm model: upper arm and forearm + hand."""

    upper_arm: Segment
    forearm_hand: Segment
    hand_length_m: float


class Subject(BaseModel):
    """A person: the input of the anthropometric model.

    The default is the paper's subject (section 4: 1.69 m, 73 kg).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)

    height_m: float = Field(
        1.69, ge=HEIGHT_RANGE_M[0], le=HEIGHT_RANGE_M[1], description="Standing height"
    )
    mass_kg: float = Field(
        73.0, ge=MASS_RANGE_KG[0], le=MASS_RANGE_KG[1], description="Body mass"
    )
    sex: Sex = "male"
    anthropometry: Anthropometry = Field(
        "winter", description="Anthropometric table: 'winter' (unisex) or 'de_leva'"
    )
    upper_arm_length_m: float | None = Field(
        None, ge=UPPER_ARM_RANGE_M[0], le=UPPER_ARM_RANGE_M[1],
        description="Measured shoulder-elbow length (instead of the table's fraction of height)")
    forearm_length_m: float | None = Field(
        None, ge=FOREARM_RANGE_M[0], le=FOREARM_RANGE_M[1],
        description="Measured elbow-wrist length (instead of the table's fraction of height)")

    def segments(self) -> ArmSegments:
        """Segment lengths, masses, centres of mass and inertias from the chosen table."""
        height, mass = self.height_m, self.mass_kg
        l_upper = self.upper_arm_length_m or UPPER_ARM_LENGTH_FRACTION * height
        l_fore = self.forearm_length_m or FOREARM_LENGTH_FRACTION * height
        l_hand = HAND_LENGTH_FRACTION * height
        if self.anthropometry == "winter":
            upper = _from_fractions(_WINTER_UPPER_ARM, mass, l_upper)
            fore = _from_fractions(_WINTER_FOREARM_HAND, mass, l_fore)
        else:
            table = _DE_LEVA[self.sex]
            upper = _from_fractions(table["upper_arm"], mass, l_upper)
            forearm = _from_fractions(table["forearm"], mass, l_fore)
            hand = _from_fractions(table["hand"], mass, _DE_LEVA_MET3_FRACTION[self.sex] * height)
            fore = _combine(forearm, hand, hand_offset_m=l_fore)
        return ArmSegments(
            upper_arm=_with_radius(upper, l_upper),
            forearm_hand=_with_radius(fore, l_fore),
            hand_length_m=l_hand,
        )

    def label(self) -> str:
        measured = "".join(
            f", {what} {length:.3f} m" for what, length in
            (("upper arm", self.upper_arm_length_m), ("forearm", self.forearm_length_m))
            if length is not None)
        return (f"{self.height_m:.2f} m, {self.mass_kg:.0f} kg, {self.sex}, "
                f"{self.anthropometry}{measured}")


def _from_fractions(f: _SegmentFractions, body_mass_kg: float, length_m: float) -> Segment:
    m = f.mass * body_mass_kg
    return Segment(
        length_m=length_m,
        mass_kg=m,
        com_m=f.com * length_m,
        inertia_kgm2=m * (f.r_gyr * length_m) ** 2,
        radius_m=0.0,
    )


def _combine(proximal: Segment, distal: Segment, hand_offset_m: float) -> Segment:
    """One rigid body from two segments in line, the distal one starting at ``hand_offset_m``."""
    m = proximal.mass_kg + distal.mass_kg
    c_distal = hand_offset_m + distal.com_m
    com = (proximal.mass_kg * proximal.com_m + distal.mass_kg * c_distal) / m
    inertia = (
        proximal.inertia_kgm2
        + proximal.mass_kg * (proximal.com_m - com) ** 2
        + distal.inertia_kgm2
        + distal.mass_kg * (c_distal - com) ** 2
    )
    return Segment(
        length_m=proximal.length_m, mass_kg=m, com_m=com, inertia_kgm2=inertia, radius_m=0.0
    )


def _with_radius(seg: Segment, length_m: float) -> Segment:
    # Radius of a cylinder of soft tissue (density ≈ 1060 kg/m³) with the segment's
    # mass and length: only used to draw the arm at a plausible thickness.
    radius = math.sqrt(seg.mass_kg / (1060.0 * math.pi * length_m))
    return dataclasses.replace(seg, radius_m=radius)
