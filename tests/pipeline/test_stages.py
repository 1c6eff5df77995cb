"""The stage bodies' small parts that need no campaign."""
import dataclasses


def test_fit_takes_rtol_says_what_fit_settings_has():
    from beadflow.fit import FitSettings
    from beadflow.pipeline.stages import fit_takes_rtol

    assert fit_takes_rtol() == ("rtol" in {f.name for f in dataclasses.fields(FitSettings)})
