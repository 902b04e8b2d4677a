"""Shared fixtures and helpers of the test suite."""

import os
from pathlib import Path

import numpy as np
import pytest

from tracker.body import Body
from tracker.camera import Camera
from tracker.camera.rig import Rig

#: The five shared motion clips (walk, run, kick, punch, dance_a .trc) some tests read: the folder
#: $TRACKER_MOTIONS, else ../shared/data/motions beside the repository. They are the DeepMimic
#: humanoid3d clips (Peng et al. 2018; the pybullet wheel's pybullet_data/data/motions/)
#: converted to TRC by forward kinematics; tracker/data/ ships walk and kick (its README.md).
SHARED_MOTIONS = Path(
    os.environ.get("TRACKER_MOTIONS")
    or Path(__file__).resolve().parents[1].parent / "shared" / "data" / "motions"
)
#: Why the tests that need them skip, and where to get them.
NO_SHARED_MOTIONS = (
    f"shared motion clips not available: these tests read walk, run, kick, punch and dance_a .trc from "
    f"{SHARED_MOTIONS} (set TRACKER_MOTIONS to another folder); they are the DeepMimic humanoid3d clips "
    "(pybullet's pybullet_data/data/motions/) converted to TRC joint centres by forward kinematics, "
    "see tracker/data/README.md (walk and kick ship there)"
)


@pytest.fixture(scope="module")
def body():
    """The shipped default body."""
    return Body.from_urdf()


@pytest.fixture(scope="module")
def rig():
    """A small ring of 3 cameras, 160x120."""
    return Rig.ring(3, (160, 120))


def random_rig(rng, n=4, size=(320, 240), distortion=True):
    """Cameras 3-5 m from the body, random heading, height and roll, mild distortion."""
    cams = []
    for i in range(n):
        heading = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(3.0, 5.0)
        centre = (r * np.cos(heading), r * np.sin(heading), rng.uniform(0.3, 2.5))
        target = (rng.normal(0, 0.1), rng.normal(0, 0.1), rng.uniform(0.7, 1.1))
        dist = rng.normal(0, [0.05, 0.02, 0.002, 0.002, 0.0]) if distortion else None
        cams.append(
            Camera.look_at(f"r{i}", centre, target, size, rng.uniform(50, 65), rng.uniform(-20, 20), dist)
        )
    return Rig(tuple(cams))
