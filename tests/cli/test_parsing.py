"""The list readers every command shares: values, and one line naming the option when wrong."""
import pytest

from beadflow.cli.parsing import parse_floats, parse_pair
from beadflow.errors import InputError, OptionError
from beadflow.units import to_si


def test_numbers_separated_by_commas():
    assert parse_floats("0.1, 10,1e4", "--transects") == (0.1, 10.0, 1e4)
    assert parse_floats("", "--sigmas") == () and parse_floats(None, "--sigmas") == ()
    assert parse_floats("1,,2, ", "--sigmas") == (1.0, 2.0)
    assert parse_pair("1e-5,1e6", "--range") == (1e-5, 1e6) and parse_pair(None, "--range") is None


def test_a_converter_reads_units():
    pressure = lambda v: to_si(v, "[pressure]", key="--scan-E-s")  # noqa: E731
    assert parse_pair("100 Pa, 10 MPa", "--scan-E-s", convert=pressure) == (100.0, 1e7)
    with pytest.raises(InputError, match="--scan-E-s"):  # the converter's own message is kept
        parse_pair("100 Pa, 10 m", "--scan-E-s", convert=pressure)


@pytest.mark.parametrize("call, fragments", [
    (lambda: parse_floats("1,x", "--transects"), ("--transects='1,x'", "comma-separated numbers")),
    (lambda: parse_pair("1,2,3", "--range"), ("--range='1,2,3'", "expected LOW,HIGH")),
    (lambda: parse_pair("1", "--S-range"), ("--S-range='1'", "expected LOW,HIGH")),
    (lambda: parse_floats("1;2", "--sigmas", example="'1, 2'"), ("--sigmas='1;2'", "such as '1, 2'")),
])
def test_one_line_naming_the_option(call, fragments):
    with pytest.raises(OptionError) as err:
        call()
    text = str(err.value)
    assert "\n" not in text and all(f in text for f in fragments), text


def test_the_map_commands_solver_defaults_are_the_maps_own():
    """`beadflow map` spells its defaults without importing the map module (no numpy for --help): they must be
    the module's constants, or the CLI's map differs from `compute_map`'s (3 cells near the edge need 512 nodes)."""
    import inspect

    from beadflow.cli import cmd_map
    from beadflow.maps.regime import MAP_MAX_NODES, MAP_RTOL

    defaults = {k: p.default.default for k, p in inspect.signature(cmd_map.map_cmd).parameters.items()}
    assert defaults["max_nodes"] == MAP_MAX_NODES
    assert defaults["rtol"] == MAP_RTOL
