"""bws study rope on the sweep executor: the same rows as the serial study."""

from analysis import rope_study as rs


def test_the_rope_study_on_dask_equals_the_serial_study(tmp_path):
    from bws_mj.sweep.tasks import TaskExecutor

    kw = {"gainsets": ("rate_5khz_rope",), "presets": ("polyester-6mm",), "duration_s": 1.0}
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    serial = rs.run_study(tmp_path / "a", **kw)
    seen = []
    with TaskExecutor(workers=1, progress=False, label="rope") as ex:
        dask = rs.run_study(tmp_path / "b", executor=ex, progress=seen.append, **kw)
    assert len(serial["rows"]) == len(rs.INERTIA_FACTORS)
    assert [r["ended"] for r in serial["rows"]] == ["completed"] * len(rs.INERTIA_FACTORS)
    assert dask["rows"] == serial["rows"]  # same runs, same order, same figures
    assert seen == dask["rows"]  # progress reports each row as its task ends
    assert (tmp_path / "b" / "rope.md").read_text() == (tmp_path / "a" / "rope.md").read_text()
