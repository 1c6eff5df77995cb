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
