import matplotlib.image

from beadflow.lab.ingest import IngestSettings, analyse_run
from beadflow.lab.qc import qc_figure


def test_qc_figure_is_a_png_and_redraws_identically(generated, tmp_path):
    analysis = analyse_run(generated("flexible-sics")[0], IngestSettings(figure=False))
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    qc_figure(analysis, a)
    qc_figure(analysis, b)
    image = matplotlib.image.imread(a)
    assert image.shape[0] > 600 and image.shape[1] > 800
    assert a.read_bytes() == b.read_bytes()


def test_long_curves_are_drawn_as_their_envelope():
    """Issue 10, item 7: the figure costs the same for a day-long log, and keeps spikes and emptyings."""
    import numpy as np

    from beadflow.lab.qc import envelope

    rng = np.random.default_rng(3)
    x = np.arange(1_000_003) / 10.0
    y = np.cumsum(rng.normal(size=x.size))
    y[123_457] += 500.0  # a spike
    y[700_000:700_010] -= 900.0  # an emptying
    xs, ys = envelope(x, y, 2000)
    assert len(xs) <= 2000 and np.all(np.diff(xs) >= 0)
    assert ys.max() == y.max() and ys.min() == y.min()
    size = -(-len(x) // 1000)
    for k in (0, 123_457 // size, 999):  # every slice keeps its own minimum and maximum
        part = y[k * size:(k + 1) * size]
        assert part.max() in ys and part.min() in ys
    short = np.arange(10.0)
    assert envelope(short, short, 2000)[0] is short
