"""MuJoCo is optional: the core never imports it, and without it the hint says what to do."""

import subprocess
import sys


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)


def test_importing_lumptrack_does_not_import_mujoco():
    done = _run(
        "import sys, lumptrack\n"
        "import lumptrack.sim.simulate, lumptrack.studies.sweep, lumptrack.studies.mujoco_study\n"
        "assert 'mujoco' not in sys.modules, 'the core imported mujoco'\n"
        "assert 'MujocoPlant' in lumptrack.__all__\n"
        "print('ok')"
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_without_mujoco_the_core_works_and_mujoco_plant_names_the_extra():
    done = _run(
        "import sys\n"
        "sys.modules['mujoco'] = None  # as if it were not installed\n"
        "import lumptrack\n"
        "robot = lumptrack.load_robot('rr')\n"
        "try:\n"
        "    lumptrack.MujocoPlant\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    assert done.returncode == 0, done.stderr
    assert "pip install 'lumptrack[mujoco]'" in done.stdout


def test_an_unknown_attribute_is_still_an_attribute_error():
    done = _run(
        "import lumptrack\ntry:\n    lumptrack.NoSuchThing\nexcept AttributeError:\n    print('ok')"
    )
    assert done.stdout.strip() == "ok", done.stderr


def test_star_import_works_without_mujoco():
    done = _run(
        "import sys\n"
        "sys.modules['mujoco'] = None  # as if it were not installed\n"
        "from lumptrack import *\n"
        "import lumptrack\n"
        "assert 'MujocoPlant' not in lumptrack.__all__\n"
        "robot = load_robot('rr')\n"
        "print(type(robot).__name__)\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "Robot"
