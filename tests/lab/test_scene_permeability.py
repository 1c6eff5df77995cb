"""The permeability constant's convention as a scene setting: the paper's r_b^2/150 by default, Carman's
and Ergun's constants by name, and what a fitted factor on k_bar says about them."""
import pytest

from beadflow.errors import InputError
from beadflow.lab.scene import PERMEABILITY_CONVENTIONS, Scene
from tests.lab.samples import tables


def scene(**changes):
    return Scene.from_dict(tables("rigid", **changes), source="run.toml")


def test_default_is_the_papers_constant_and_names_give_carman_and_ergun():
    r_b = 0.00075
    assert scene().k_bar == pytest.approx(r_b**2 / 150) and scene().permeability_convention == "paper"
    d = 2 * r_b
    carman, ergun = scene(**{"bed.kozeny_carman": "carman"}), scene(**{"bed.kozeny_carman": "Ergun"})
    assert carman.k_bar == pytest.approx(d**2 / 180, rel=1e-14) and carman.permeability_convention == "carman"
    assert ergun.k_bar == pytest.approx(d**2 / 150, rel=1e-14) and ergun.permeability_convention == "ergun"
    assert scene(**{"bed.kozeny_carman": 100}).permeability_convention == "custom"
    assert set(PERMEABILITY_CONVENTIONS) == {"paper", "carman", "ergun"}


def test_unknown_name_is_refused_with_the_allowed_ones():
    with pytest.raises(InputError, match="paper, carman, ergun"):
        scene(**{"bed.kozeny_carman": "kozeny"})


def test_a_fitted_factor_is_read_against_the_conventions():
    s = scene()
    # a factor of 150/45 on the paper's constant is Carman's constant
    text = s.permeability_reading(150 / 45)
    assert "r_b^2/45" in text and "Carman" in text and "factor 3.33" in text
    assert "Ergun" in s.permeability_reading(4.1)
    assert "the paper's" in s.permeability_reading(1.05).split("nearest")[1]
    assert "no permeability constant" in s.permeability_reading(float("nan"))
