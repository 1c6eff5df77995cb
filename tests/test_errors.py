"""beadflow.errors: one-line messages, and errors that survive pickling whole (worker processes send them)."""
import pickle

import pytest

from beadflow import errors
from beadflow.errors import BeadflowError, InputError, OptionError, OutputError, SolverError


def _all_subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _all_subclasses(sub)


EXAMPLES = [
    BeadflowError("plain\n message"),
    InputError("bad value", path="data/run.toml", line=3, key="bed.height"),
    OutputError("not written by beadflow", path="out/x.csv"),
    SolverError("no steady state", regime="edge", hint="a smaller P", params={"P": 5.0, "S": 0.01}),
    OptionError("wall", "elastic", ("rigid", "membrane")),
    OptionError("--P", "abc", message="--P='abc'; expected a number"),
]


def test_the_examples_cover_every_error_class():
    assert {type(e) for e in EXAMPLES} == {BeadflowError, *_all_subclasses(BeadflowError)}


@pytest.mark.parametrize("exc", EXAMPLES, ids=lambda e: type(e).__name__)
def test_an_error_pickles_with_its_message_hint_and_attributes(exc):
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc) and str(back) == str(exc) and back.args == exc.args
    assert vars(back) == vars(exc)
    assert back.exit_code == exc.exit_code == 2


def test_a_hint_and_the_place_are_in_the_one_line_message():
    e = pickle.loads(pickle.dumps(SolverError("no steady state", regime="edge", hint="a smaller P")))
    assert str(e) == "edge: no steady state; try: a smaller P" and e.hint == "a smaller P" and e.regime == "edge"
    e = pickle.loads(pickle.dumps(InputError("bad value", path="run.toml", line=3, key="bed.height")))
    assert str(e) == "run.toml:3, key 'bed.height': bad value" and (e.path, e.line, e.key) == ("run.toml", 3, "bed.height")
    e = pickle.loads(pickle.dumps(OptionError("wall", "elastic", ("rigid", "membrane"))))
    assert str(e) == "wall='elastic' is not allowed; allowed: rigid, membrane" and e.allowed == ("rigid", "membrane")
    assert str(BeadflowError("plain\n message")) == "plain message"


def test_errors_module_defines_only_these():
    defined = {v for v in vars(errors).values() if isinstance(v, type) and issubclass(v, BaseException)}
    assert defined == {type(e) for e in EXAMPLES}
