"""A robot's odometry calibration kept between sessions (``gridnav robot --odometry FILE``).

What the calibration learnt of the robot's track and wheels
(:class:`services.robot.odometry.OdometryCalibration`) is written to the file
when the robot role closes, and read when the next one starts: a robot that
starts from it need not square on a line after each of its first turns to
learn them again. Its spread is widened on reading (the robot may have changed
since), and a file that is not a calibration of this robot's geometry is
ignored with a warning, as the mapping role's ``--state`` is.

The file is JSON: ``format``, ``saved`` (UTC, ISO 8601), and the calibration's
``axle_track_m``, ``track_error``, ``curvature_per_m``, ``covariance`` and
``fixes``.
"""

from __future__ import annotations

import json
import logging
import os
from datetime import datetime, timezone
from pathlib import Path

from services.robot.primitives import Motion

logger = logging.getLogger(__name__)

FORMAT = "nxt-gridnav odometry calibration 1"


def restore(motion: Motion, path: Path) -> bool:
    """Start ``motion`` from the calibration saved in ``path``; False if there is none to use."""
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        logger.info("no odometry calibration in %s yet: learning it from scratch", path)
        return False
    except (OSError, ValueError) as exc:
        logger.warning("ignoring the odometry calibration %s: %s", path, exc)
        return False
    try:
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT!r} file")
        motion.restore_calibration(doc)
    except (KeyError, TypeError, ValueError) as exc:
        logger.warning("ignoring the odometry calibration %s: %s", path, exc)
        return False
    logger.info("odometry calibration from %s: track %+.2f %%, curvature %+.3f rad/m "
                "(%d fixes)", path, 100.0 * motion.calibration.a, motion.calibration.b,
                int(doc.get("fixes", 0)))
    return True


def save(motion: Motion, path: Path) -> None:
    """Write what ``motion``'s calibration has learnt to ``path`` (atomically); nothing if it
    has had no fix."""
    if motion.calibration.fixes == 0:
        return
    doc = {"format": FORMAT, "saved": datetime.now(timezone.utc).isoformat(timespec="seconds"),
           **motion.calibration.state()}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, path)
