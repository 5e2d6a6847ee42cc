"""The examples in the docstrings of the main entry points run, and print what they say."""

import doctest
import warnings

import pytest

import lumptrack
from lumptrack.errors import LumptrackWarning

ENTRY_POINTS = (
    lumptrack.load_robot,
    lumptrack.simulate,
    lumptrack.RobustTrackingController,
    lumptrack.tracking_metrics,
    lumptrack.JointFriction,
    lumptrack.SimulationResult.plot,
)


@pytest.mark.parametrize("obj", ENTRY_POINTS, ids=lambda obj: obj.__name__)
def test_the_docstring_examples_run(obj):
    finder = doctest.DocTestFinder(recurse=False)
    tests = [t for t in finder.find(obj, obj.__name__, globs={}) if t.examples]
    assert tests, f"{obj.__name__} has no example"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LumptrackWarning)  # a load says what it chose
        for test in tests:
            runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0 and result.failed == 0, result
