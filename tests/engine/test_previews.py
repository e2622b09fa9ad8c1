"""The bake refines in front of the artist: previews as the light comes (the elements' light first,
the texels as they are lit, shots while the factors are built), the same finished lightmaps whether
or not anyone watches, and a time limit that cuts the texels' direct light short keeps every object lit."""
from __future__ import annotations

import os

import numpy as np

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.lightmaps.texel_light import TEXELS_PER_JOB
from radiosity_addon.progress import Tracker
from radiosity_addon.settings import BakeSettings
from radiosity_addon.solvers import interim
from radiosity_addon.stages import lighting

# Texels finer than the elements, so every kind of preview comes: about 60,000 texels, 1,500 elements.
SETTINGS = BakeSettings(spacing=0.15, texel_size=0.015)


def watched(monkeypatch, settings: BakeSettings = SETTINGS):
    """A bake with previews as often as they can come (no interval), and what each showed."""
    monkeypatch.setattr(interim, "INTERVAL", 0.0)
    monkeypatch.setattr("radiosity_addon.progress.PREVIEW_INTERVAL", 0.0)
    monkeypatch.setattr("radiosity_addon.progress.PREVIEW_BUDGET", 1.0)
    monkeypatch.setattr(lighting, "BATCH_SECONDS", 0.0)
    shown = []
    result = bake(scenes.cornell_box(), settings, preview=lambda lightmaps, phase: shown.append((phase, lightmaps)))
    return result, shown


def test_previews_do_not_change_the_finished_lightmaps(monkeypatch):
    alone = bake(scenes.cornell_box(), SETTINGS)
    result, shown = watched(monkeypatch)
    assert len(shown) >= 4 and result.report.previews == len(shown) == len(result.report.preview_seconds)
    for a, b in zip(alone.lightmaps, result.lightmaps):
        np.testing.assert_array_equal(a.pixels, b.pixels)
        np.testing.assert_array_equal(a.uv, b.uv)


def test_the_first_preview_is_the_elements_light_then_the_texels_as_they_are_lit(monkeypatch):
    result, shown = watched(monkeypatch)
    phases = [phase for phase, _ in shown]
    assert phases[0] == "Direct light" and phases[-1] == "Bounces"
    assert phases == sorted(phases, key=["Direct light", "Bounces"].index)
    first, final = shown[0][1], result.lightmaps
    assert all(a.width * a.height < b.width * b.height for a, b in zip(first, final))  # at the point spacing
    covered = [sum(int((m.pixels[..., 3] > 0).sum()) for m in lightmaps) for phase, lightmaps in shown[1:]
               if phase == "Direct light"]
    assert len(covered) >= 3 and covered == sorted(covered) and covered[0] < covered[-1]  # texels lit chunk by chunk
    seconds = result.report.preview_seconds
    assert seconds == sorted(seconds) and seconds[-1] <= result.report.total_seconds
    for _, lightmaps in shown:
        assert all(np.isfinite(m.pixels).all() for m in lightmaps)


def test_shots_while_the_factors_are_built_only_add_light(monkeypatch):
    """The interim shots' previews (before the first gather) lie between the direct light and the
    finished bake on every surface (their means), the texels' every lit value at least the direct's."""
    result, shown = watched(monkeypatch)
    bounces = [lightmaps for phase, lightmaps in shown if phase == "Bounces"]
    direct = [lightmaps for phase, lightmaps in shown if phase == "Direct light"][-1]
    assert len(bounces) >= 2

    for before, after in zip([direct, *bounces], [*bounces, result.lightmaps]):
        for a, b in zip(before, after):  # over the texels lit in both (the finished bake is dilated and stitched)
            both = (a.pixels[..., 3] > 0) & (b.pixels[..., 3] > 0)
            assert b.pixels[..., :3][both].mean() >= 0.99 * a.pixels[..., :3][both].mean(), a.name


def test_a_time_limit_that_cuts_the_texels_short_keeps_every_object_lit(monkeypatch):
    monkeypatch.setattr(lighting, "DIRECT_GRACE", 0.0)
    monkeypatch.setattr(lighting, "BATCH_SECONDS", 0.0)
    full = bake(scenes.cornell_box(), BakeSettings(spacing=SETTINGS.spacing, texel_size=SETTINGS.texel_size, store="irradiance"))
    settings = BakeSettings(spacing=SETTINGS.spacing, texel_size=SETTINGS.texel_size, time_limit=1e-3, store="irradiance")
    cut = bake(scenes.cornell_box(), settings)
    assert cut.report.stopped_by_time_limit
    assert any("the time limit passed while the texels took their direct light" in note for note in cut.report.notes)
    for whole, short in zip(full.lightmaps, cut.lightmaps):
        assert short is not None and np.isfinite(short.pixels).all()
        lit = short.pixels[..., 3] > 0
        assert lit.sum() > 50
        # the elements' direct light alone: darker than the finished bake, not black
        ratio = short.pixels[..., :3][lit].mean() / whole.pixels[..., :3][whole.pixels[..., 3] > 0].mean()
        assert 0.2 < ratio < 1.05, (whole.name, ratio)


def test_only_the_first_batch_of_texels_is_cut_small_and_every_texel_is_lit_once(monkeypatch):
    """Watched, the first batch lights a piece of FIRST_CHUNK_TEXELS a thread, cut from one chunk (so
    the first texels' preview comes soon); that chunk's rest and every other chunk keep their
    TEXELS_PER_JOB (small chunks cost more a texel)."""
    batches = []
    runner = lighting.local_texel_runner

    def recording(job, chunks, progress, should_cancel):
        batches.append([len(c.position) for c in chunks])
        return runner(job, chunks, progress, should_cancel)

    monkeypatch.setattr(lighting, "local_texel_runner", recording)
    result, _ = watched(monkeypatch)
    threads = os.cpu_count() or 1
    jobs = -(-result.report.texel_count // TEXELS_PER_JOB)
    assert jobs > threads  # the scene has chunks past the first batch's
    assert batches[0] == [lighting.FIRST_CHUNK_TEXELS] * threads
    later = [size for batch in batches[1:] for size in batch]
    last = result.report.texel_count - (jobs - 1) * TEXELS_PER_JOB  # the last chunk's texels
    whole = {TEXELS_PER_JOB, last} | {size - threads * lighting.FIRST_CHUNK_TEXELS for size in (TEXELS_PER_JOB, last)}
    assert set(later) <= whole and len(later) == jobs  # a chunk each, or the cut one's rest
    assert sum(batches[0]) + sum(later) == result.report.texel_count


def test_each_chunk_of_texels_holds_runs_from_all_over_the_lightmaps(monkeypatch):
    """Watched without a time limit, a chunk is runs of SHUFFLED_BLOCK neighbouring texels from all
    over the lightmaps (so the pace of the first chunks is the phase's): every whole chunk reaches
    across most of the box on every axis, where a chunk of texels in order lies on a wall or two."""
    chunks = []
    runner = lighting.local_texel_runner

    def recording(job, batch, progress, should_cancel):
        chunks.extend(batch)
        return runner(job, batch, progress, should_cancel)

    monkeypatch.setattr(lighting, "local_texel_runner", recording)
    result, _ = watched(monkeypatch)
    whole = [c for c in chunks if len(c.position) == TEXELS_PER_JOB]
    extent = np.ptp(np.concatenate([c.position for c in chunks]), axis=0)
    assert whole and all((np.ptp(c.position, axis=0) > 0.8 * extent).all() for c in whole)
    order = lighting._texel_order(result.report.texel_count, shuffled=True)
    np.testing.assert_array_equal(np.sort(order), np.arange(result.report.texel_count))
    starts = order[np.flatnonzero(np.diff(order) != 1) + 1]  # where a run begins, past the first
    assert len(starts) and (starts % lighting.SHUFFLED_BLOCK == 0).all()  # runs of neighbours, not in order


def test_a_time_limit_after_the_first_batch_keeps_the_texels_it_lit(monkeypatch):
    """With a time limit the chunks go in order, so those lit are a prefix: out of time after the
    first batch, the bake keeps exactly its pieces' texels (and says how many)."""
    monkeypatch.setattr(lighting, "DIRECT_GRACE", 0.0)
    runner = lighting.local_texel_runner

    def then_out_of_time(job, chunks, progress, should_cancel):
        lit = runner(job, chunks, progress, should_cancel)
        monkeypatch.setattr(Tracker, "out_of_time", lambda self, grace=0.0: True)
        return lit

    monkeypatch.setattr(lighting, "local_texel_runner", then_out_of_time)
    settings = BakeSettings(spacing=SETTINGS.spacing, texel_size=SETTINGS.texel_size, time_limit=600.0, store="irradiance")
    cut = bake(scenes.cornell_box(), settings)
    threads = os.cpu_count() or 1
    assert f": {threads * lighting.FIRST_CHUNK_TEXELS:,} of {cut.report.texel_count:,} lit" in " ".join(cut.report.notes)
    for lightmap in cut.lightmaps:
        assert np.isfinite(lightmap.pixels).all() and (lightmap.pixels[..., 3] > 0).any()


def test_the_time_left_counts_the_filters_after_the_last_chunk_of_texels(monkeypatch):
    """The gathering texels' smoothing and the hot elements' corrections run after the last chunk:
    while they run, the time left holds their modelled seconds (here made 100 s); once done, the
    phase's tail is what it was."""
    monkeypatch.setattr(lighting, "refining_seconds", lambda gathering, texels, hot: 100.0)
    told = []
    bake(scenes.cornell_box(), SETTINGS, progress=lambda p: told.append(p),
         preview=lambda lightmaps, phase: None)
    at = next(k for k, p in enumerate(told) if p.detail == "smoothing")
    assert told[at].seconds_left is not None and told[at].seconds_left >= 100.0
    assert all(p.seconds_left is None or p.seconds_left < 100.0 for p in told[at + 1:])
