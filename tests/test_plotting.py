"""Figures: rendering in a forked child gives the very bytes of rendering here, and SVG reruns repeat."""
import os

import numpy as np

from beadflow import forked, plotting


def _figure(seed=0):
    fig, ax = plotting.subplots(figsize=(3, 2))
    x = np.random.default_rng(seed).random(50)
    ax.loglog(np.arange(1, 51), 1 + x, "o-")
    ax.contourf(np.arange(5), np.arange(4), np.arange(20).reshape(4, 5) % 3, hatches=["//", "xx", ""])
    ax.set_title(r"a map $\mathcal{S}$")
    return fig


def test_svg_reruns_are_byte_identical():
    """Two separately drawn figures of the same content (a rerun): the same SVG bytes (ids are salted)."""
    assert plotting.figure_bytes(_figure(), "svg") == plotting.figure_bytes(_figure(), "svg")
    assert plotting.figure_bytes(_figure(), "svg") != plotting.figure_bytes(_figure(seed=1), "svg")


def test_background_render_equals_a_render_here():
    fig = _figure()
    pending = plotting.render_in_background(fig, "svg")
    png = plotting.figure_bytes(fig, "png")  # the caller draws meanwhile, as write_map does
    assert pending() == plotting.figure_bytes(fig, "svg")
    assert png.startswith(b"\x89PNG")


def test_a_failed_child_falls_back_to_rendering_here(monkeypatch):
    """The child dies before sending (here: it exits at once): the bytes are still right, drawn in this process."""
    monkeypatch.setattr(forked, "_child", lambda send, *a: os._exit(3))
    fig = _figure()
    assert plotting.render_in_background(fig, "svg")() == plotting.figure_bytes(fig, "svg")


def test_a_png_carries_its_drawing_tag_and_only_a_png_has_one():
    fig = _figure()
    png = plotting.figure_bytes(fig, "png", dpi=40, tag="fit; pressure in mbar; é")
    assert plotting.png_tag(png) == "fit; pressure in mbar; é"
    assert plotting.png_tag(plotting.figure_bytes(fig, "png", dpi=40)) is None
    assert plotting.png_tag(plotting.figure_bytes(fig, "svg")) is None
    assert plotting.png_tag(png[:40]) is None  # cut short: no tag read past the end
