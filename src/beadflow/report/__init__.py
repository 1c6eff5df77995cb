"""The campaign's reproducibility report: ``report.json`` (every number), HTML and PDF.

- :mod:`~beadflow.report.assemble`: gathers the stage outputs into sections and ``report.json``;
- :mod:`~beadflow.report.figures`: the report's own figures (the campaign's regime map, ...);
- :mod:`~beadflow.report.build`: writes the self-contained HTML and the PDF.
"""
