r"""Values that look like the wrong unit, in robot limit sheets and sensor profiles.

``svcctl verify-limits`` reports each as a problem naming the field and the likely unit. The
thresholds are physical: no arm joint turns faster than :data:`VELOCITY_DEG_SUSPECT`, and so on.
A value past one is far more likely a datasheet figure copied in the datasheet's unit (degrees,
milliseconds, millimetres) than a real robot or sensor:

=====================================  =================================  ======================
field                                  problem when                       likely unit
=====================================  =================================  ======================
``position_min`` / ``position_max``    ``|q| > 2 pi + 0.1`` rad           degrees
``velocity_max``                       ``> 20`` rad/s                     deg/s
``acceleration_max``                   ``> 150`` rad/s^2                  deg/s^2
``jerk_max``                           ``> 1e5`` rad/s^3                  deg/s^3
``jerk_max`` < ``acceleration_max``    jerk ramp ``a / j > 1`` s (Eq. 2)  swapped / other units
``t_acq_s``                            ``> 1`` s                          milliseconds
``fov_horizontal_deg`` / ``_vertical`` ``<= pi`` (3.1416)                 radians
scanner ``angle_max_deg - angle_min``  ``<= 2 pi`` (6.2832)               radians
``range_min_m``                        ``> 10`` m                         millimetres
``range_max_m``                        ``> 300`` m                        millimetres
``noise_std_m``                        ``> 0.5`` m                        millimetres
``position_uncertainty_m``             ``> 5`` m                          millimetres
=====================================  =================================  ======================
"""

from __future__ import annotations

import math
from typing import Any

from ..config.sensor_profile import SensorProfile
from ..errors import Problem

#: A position limit whose magnitude exceeds this [rad] is probably in degrees.
POSITION_DEG_SUSPECT = 2.0 * math.pi + 0.1
#: A velocity limit above this [rad/s] is probably in deg/s (no arm joint turns 3 rev/s).
VELOCITY_DEG_SUSPECT = 20.0
#: An acceleration limit above this [rad/s^2] is probably in deg/s^2 (arms: 5-50 rad/s^2).
ACCELERATION_DEG_SUSPECT = 150.0
#: A jerk limit above this [rad/s^3] is probably in deg/s^3 (the Panda's largest: 1e4 rad/s^3).
JERK_DEG_SUSPECT = 1.0e5
#: A sensor latency above this [s] is probably in milliseconds.
T_ACQ_MS_SUSPECT_S = 1.0
#: A field of view at most this [deg] is probably in radians (pi rad = 180 deg).
FOV_RAD_SUSPECT_DEG = math.pi
#: A scan span at most this [deg] is probably in radians.
SCAN_SPAN_RAD_SUSPECT_DEG = 2.0 * math.pi
#: Lengths [m] above which a sensor figure is probably in millimetres.
RANGE_MIN_MM_SUSPECT_M = 10.0
RANGE_MAX_MM_SUSPECT_M = 300.0
NOISE_MM_SUSPECT_M = 0.5
UNCERTAINTY_MM_SUSPECT_M = 5.0


def exact(v: float) -> str:
    """``v`` as short as ``:g`` when that reads back as the same float, else its full repr: a
    printed number can always be copied back into a sheet."""
    short = f"{v:g}"
    return short if float(short) == v else repr(float(v))


def _num(entry: dict[str, Any], key: str) -> float | None:
    v = entry.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def joint_unit_problems(entry: dict[str, Any], joint: str, file: str) -> list[Problem]:
    """A raw ``[[joints]]`` entry's values that look like degrees (or swapped a and j)."""
    out = []
    for key in ("position_min", "position_max"):
        v = _num(entry, key)
        if v is not None and abs(v) > POSITION_DEG_SUSPECT:
            out.append(
                Problem(
                    f"{exact(v)} rad is more than a full turn; is it in degrees "
                    f"({math.radians(v):.4g} rad)?",
                    file,
                    key,
                    joint,
                )
            )
    for key, limit, unit in (
        ("velocity_max", VELOCITY_DEG_SUSPECT, "rad/s"),
        ("acceleration_max", ACCELERATION_DEG_SUSPECT, "rad/s^2"),
        ("jerk_max", JERK_DEG_SUSPECT, "rad/s^3"),
    ):
        v = _num(entry, key)
        if v is not None and v > limit:
            deg_unit = unit.replace("rad", "deg")
            out.append(
                Problem(
                    f"{exact(v)} {unit} is above {limit:g} {unit}; is it in {deg_unit} "
                    f"({math.radians(v):.4g} {unit})?",
                    file,
                    key,
                    joint,
                )
            )
    a, j = _num(entry, "acceleration_max"), _num(entry, "jerk_max")
    if a is not None and j is not None and 0.0 < j < a:
        out.append(
            Problem(
                f"jerk_max ({exact(j)} rad/s^3) is below acceleration_max ({exact(a)} rad/s^2): "
                "the jerk "
                f"ramp a/j would take {a / j:.3g} s (Eq. 2); are the two swapped or in other "
                "units?",
                file,
                "jerk_max",
                joint,
            )
        )
    return out


def sensor_unit_problems(sensor: SensorProfile, file: str) -> list[Problem]:
    """A sensor profile's values that look like milliseconds, radians or millimetres."""
    out = []

    def mm(field: str, v: float, limit: float) -> None:
        if v > limit:
            out.append(
                Problem(
                    f"{exact(v)} m is above {limit:g} m; is it in millimetres ({v / 1000.0:.4g} m)?",
                    file,
                    field,
                )
            )

    if sensor.t_acq_s > T_ACQ_MS_SUSPECT_S:
        out.append(
            Problem(
                f"{exact(sensor.t_acq_s)} s is above {T_ACQ_MS_SUSPECT_S:g} s, longer than any "
                f"sensor's latency; is it in milliseconds ({sensor.t_acq_s / 1000.0:.4g} s)?",
                file,
                "t_acq_s",
            )
        )
    mm("position_uncertainty_m", sensor.position_uncertainty_m, UNCERTAINTY_MM_SUSPECT_M)
    if sensor.camera is not None:
        cam = sensor.camera
        for key in ("fov_horizontal_deg", "fov_vertical_deg"):
            v = float(getattr(cam, key))
            if v <= FOV_RAD_SUSPECT_DEG:
                out.append(
                    Problem(
                        f"{exact(v)} deg is at most {FOV_RAD_SUSPECT_DEG:.4f} deg (pi); is it in "
                        f"radians ({math.degrees(v):.4g} deg)?",
                        file,
                        f"camera.{key}",
                    )
                )
        mm("camera.range_min_m", cam.range_min_m, RANGE_MIN_MM_SUSPECT_M)
        mm("camera.range_max_m", cam.range_max_m, RANGE_MAX_MM_SUSPECT_M)
        mm("camera.noise_std_m", cam.noise_std_m, NOISE_MM_SUSPECT_M)
    if sensor.scanner is not None:
        sc = sensor.scanner
        span = sc.angle_max_deg - sc.angle_min_deg
        if span <= SCAN_SPAN_RAD_SUSPECT_DEG:
            out.append(
                Problem(
                    f"the scan spans {exact(span)} deg, at most {SCAN_SPAN_RAD_SUSPECT_DEG:.4f} "
                    f"deg (2 pi); are angle_min_deg / angle_max_deg in radians "
                    f"({math.degrees(span):.4g} deg)?",
                    file,
                    "scanner.angle_max_deg",
                )
            )
        mm("scanner.range_min_m", sc.range_min_m, RANGE_MIN_MM_SUSPECT_M)
        mm("scanner.range_max_m", sc.range_max_m, RANGE_MAX_MM_SUSPECT_M)
        mm("scanner.noise_std_m", sc.noise_std_m, NOISE_MM_SUSPECT_M)
    return out
