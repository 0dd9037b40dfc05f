"""``cevkf run`` and ``cevkf report`` as a user drives them, and the page in a real browser.

One short simulated shot is run once (batch, smoother, report); every test
reads that run. The page's numbers are checked against the result files it was
made from, its figures' drawn data against the tables, and the page itself is
rendered by headless Chromium (a screenshot of the expected size, no console
message).
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from functools import partial
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.browser import chromium_path, render
from tests.helpers import run_cevkf

pytestmark = pytest.mark.slow

SCREEN = (1280, 900)


_run = partial(run_cevkf, env={"PYTHONWARNINGS": "error::RuntimeWarning"})


@pytest.fixture(scope="module")
def shot_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("report") / "shot"
    out = _run("simulate", "-o", str(d), "--seed", "5", "--duration", "0.12", "--rate", "1500",
               "--pressure-truth", "fads", "-q")  # fmt: skip
    assert out.returncode == 0, out.stderr
    return d


@pytest.fixture(scope="module")
def run_dir(shot_dir: Path) -> tuple[Path, subprocess.CompletedProcess[str]]:
    d = shot_dir.parent / "run"
    out = _run("run", str(shot_dir), "-o", str(d), "-q")
    assert out.returncode == 0, out.stderr
    return d, out


class _Tables(HTMLParser):
    """Every <table> of a page as rows of cell texts, keyed by the section holding it."""

    def __init__(self) -> None:
        super().__init__()
        self.section = ""
        self.tables: dict[str, list[list[list[str]]]] = {}
        self._cell: list[str] | None = None
        self._row: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "section":
            self.section = dict(attrs).get("id") or ""
        elif tag == "table":
            self.tables.setdefault(self.section, []).append([])
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr":
            self.tables[self.section][-1].append(self._row)


def _tables(page: str) -> dict[str, list[list[list[str]]]]:
    p = _Tables()
    p.feed(page)
    return p.tables


def test_run_writes_both_result_sets_and_the_report(run_dir) -> None:  # type: ignore[no-untyped-def]
    d, out = run_dir
    assert sorted(p.name for p in d.iterdir()) == ["batch", "report.html", "run.json", "smooth"]
    assert (d / "batch" / "summary.json").is_file() and (d / "smooth" / "nis.csv").is_file()
    assert out.stdout.strip().splitlines()[-1] == f"report: {d / 'report.html'}"
    doc = json.loads((d / "run.json").read_text())
    assert doc["report"] == "report.html" and Path(doc["shot_dir"]).is_absolute()
    # The options each estimator ran with are recorded (what the report's settings show).
    settings = json.loads((d / "smooth" / "summary.json").read_text())["settings"]
    assert settings["filter"] == "ekf" and settings["gate"] == 25.0


def test_run_warns_what_batch_and_smooth_warn(run_dir, shot_dir: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # Every warning of the two jobs run alone reaches the user of `cevkf run` once.
    _d, out = run_dir
    said = [ln.split(": warning: ", 1)[1] for ln in out.stderr.splitlines() if ": warning: " in ln]
    alone = []
    for job in ("batch", "smooth"):
        res = _run(job, str(shot_dir), "-o", str(tmp_path / job), "-q")
        assert res.returncode == 0, res.stderr
        alone += [
            ln.split(": warning: ", 1)[1] for ln in res.stderr.splitlines() if ": warning: " in ln
        ]
    assert alone, "the shot should give the jobs something to warn about"
    assert sorted(set(alone)) == sorted(said)


def test_the_page_is_self_contained(run_dir) -> None:  # type: ignore[no-untyped-def]
    page = (run_dir[0] / "report.html").read_text()
    assert "<script" not in page.lower()
    # Every src/href is embedded data or an anchor on the page; no URL anywhere.
    refs = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page)
    assert refs and all(r.startswith(("data:", "#")) for r in refs), set(refs)
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", page.replace("data:", ""))
    images = re.findall(r'<img src="data:image/png;base64,', page)
    assert len(images) == 6  # flight, errors, NIS/NEES, residuals, spectra, nose tap vs radar
    anchors = set(re.findall(r'href="#([^"]+)"', page))
    assert anchors == set(re.findall(r'<section id="([^"]+)"', page))


def test_the_calibration_table_is_taps_csv(run_dir, shot_dir: Path) -> None:  # type: ignore[no-untyped-def]
    d = run_dir[0]
    table = _tables((d / "report.html").read_text())["scale-and-bias-per-tap"][0]
    head, rows = table[0], table[1:]
    truth = pd.read_csv(shot_dir / "truth_taps.csv")
    for name, label in (("batch", "batch minvar"), ("smooth", "smoother (ekf)")):
        taps = pd.read_csv(d / name / "taps.csv")
        s = head.index(f"scale, {label}")
        b = head.index(f"bias (Pa), {label}")
        for row, (_, tap) in zip(rows, taps.iterrows(), strict=True):
            assert row[0] == tap["tap"]
            assert float(row[s]) == pytest.approx(tap["scale"], abs=5e-6)
            assert float(row[s + 1]) == pytest.approx(tap["scale_sigma"], abs=5e-6)
            assert float(row[b]) == pytest.approx(tap["bias_pa"], abs=0.5)
            assert float(row[b + 1]) == pytest.approx(tap["bias_sigma_pa"], abs=0.5)
    t = head.index("scale, truth")
    np.testing.assert_allclose([float(r[t]) for r in rows], truth["scale"], atol=5e-6)


def test_the_flight_figure_draws_three_sigma_from_the_tables(run_dir, shot_dir: Path) -> None:  # type: ignore[no-untyped-def]
    from cevkf.report.build import flight_series
    from cevkf.report.figures import flight_figure
    from cevkf.report.results import read_report_inputs

    inputs = read_report_inputs(run_dir[0])
    series = flight_series(inputs)
    assert [s.label for s in series] == ["filter (ekf)", "smoother (ekf)", "batch minvar"]
    fig = flight_figure(series, pd.read_csv(shot_dir / "truth.csv"))
    files = {"filter (ekf)": "smooth/filtered.csv", "smoother (ekf)": "smooth/estimates.csv",
             "batch minvar": "batch/estimates.csv"}  # fmt: skip
    for ax, (col, sig) in zip(fig.axes, (("mach", "mach_sigma"), ("alpha_deg", "alpha_sigma_deg"),
                                         ("beta_deg", "beta_sigma_deg")), strict=True):  # fmt: skip
        assert ax.get_xlabel() in ("", "time after muzzle exit (s)") and ax.get_ylabel()
        bands = {c.get_label(): c for c in ax.collections}
        for label, f in files.items():
            est = pd.read_csv(run_dir[0] / f)
            verts = bands[f"{label} ±3σ"].get_paths()[0].vertices
            t = est["t_s"].to_numpy()
            top = (est[col] + 3 * est[sig]).to_numpy()
            low = (est[col] - 3 * est[sig]).to_numpy()
            # The band's polygon has, at every instant, the value plus and minus 3 sigma.
            for i in range(0, len(est), max(1, len(est) // 40)):
                ys = verts[verts[:, 0] == t[i], 1]
                assert np.isclose(ys, top[i], rtol=1e-12).any(), (label, col, i)
                assert np.isclose(ys, low[i], rtol=1e-12).any(), (label, col, i)


def test_page_numbers_match_the_summaries(run_dir) -> None:  # type: ignore[no-untyped-def]
    d = run_dir[0]
    page = (d / "report.html").read_text()
    nis = json.loads((d / "smooth" / "summary.json").read_text())["nis"]
    rows = _tables(page)["consistency-nis-and-nees"][0]
    got = {r[0]: r[1] for r in rows[1:]}
    assert float(got["filter (ekf): NIS / dof over the shot"]) == pytest.approx(
        nis["nis_per_dof"], abs=5e-5
    )
    # The per-instant NIS file sums to the shot's NIS / dof in summary.json.
    tab = pd.read_csv(d / "smooth" / "nis.csv")
    assert tab["nis"].sum() / tab["nis_dof"].sum() == pytest.approx(nis["nis_per_dof"], rel=1e-9)
    # Warnings of the runs reach the page.
    for name in ("batch", "smooth"):
        for w in json.loads((d / name / "summary.json").read_text())["warnings"]:
            assert html.escape(w) in page


def test_the_model_error_table_is_the_summaries(run_dir) -> None:  # type: ignore[no-untyped-def]
    """The page's pressure-model section: each estimator's outcome and the correction's
    effect on the flight as summary.json has them."""
    d = run_dir[0]
    rows = _tables((d / "report.html").read_text())["pressure-model-error"][0]
    got = {r[0]: r for r in rows[1:]}
    for name in ("batch", "smooth"):
        me = json.loads((d / name / "summary.json").read_text())["model_error"]
        row = next(
            r for k, r in got.items() if k.startswith("batch" if name == "batch" else "smoother")
        )
        assert row[1] == me["outcome"]
        fe = me["flight_effect"]
        assert set(fe) == {"mach_rms", "alpha_rms_deg", "beta_rms_deg", "mach_max",
                           "alpha_max_deg", "beta_max_deg"}  # fmt: skip
        m, a, b = (float(v) for v in row[4].split(" / "))
        assert m == pytest.approx(fe["mach_rms"], abs=5e-5)
        assert a == pytest.approx(fe["alpha_rms_deg"], abs=5e-4)
        assert b == pytest.approx(fe["beta_rms_deg"], abs=5e-4)
        assert fe["alpha_max_deg"] >= fe["alpha_rms_deg"]


def test_report_of_a_single_result_set_and_the_output_rules(run_dir, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    d = run_dir[0]
    single = tmp_path / "batch"
    shutil.copytree(d / "batch", single)
    res = _run("report", str(single))
    assert res.returncode == 0, res.stderr
    page = (single / "report.html").read_text()
    assert "batch minvar" in page and "smoother (ekf)" not in page
    assert "Normalised innovations" not in page  # no filter: NEES only
    # An existing report is refused without --force, and left as it was.
    again = _run("report", str(single))
    assert again.returncode == 3 and "report.html" in again.stderr
    assert (single / "report.html").read_text() == page
    assert _run("report", str(single), "--force").returncode == 0


def test_bad_input_names_the_file_column_and_row(run_dir, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    d = run_dir[0]
    empty = tmp_path / "empty"
    empty.mkdir()
    res = _run("report", str(empty))
    assert res.returncode == 3 and "summary.json" in res.stderr and str(empty) in res.stderr
    assert not (empty / "report.html").exists()
    broken = tmp_path / "smooth"
    shutil.copytree(d / "smooth", broken)
    est = pd.read_csv(broken / "estimates.csv")
    est["alpha_sigma_deg"] = est["alpha_sigma_deg"].astype(object)
    est.loc[6, "alpha_sigma_deg"] = "0.5x"
    est.to_csv(broken / "estimates.csv", index=False)
    res = _run("report", str(broken))
    assert res.returncode == 3, res.stderr
    assert "estimates.csv" in res.stderr and "alpha_sigma_deg" in res.stderr
    assert "row 7" in res.stderr
    assert sorted(p.name for p in broken.iterdir()) == sorted(
        p.name for p in (d / "smooth").iterdir()
    )


def test_a_shot_that_is_not_the_results_is_refused(run_dir, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from cevkf.resources import data_path

    res = _run("report", str(run_dir[0]), "-o", str(tmp_path / "r.html"),
               "--shot", str(data_path("sample_shot")))  # fmt: skip
    assert res.returncode == 3 and "shot_id" in res.stderr and "shot.json" in res.stderr
    assert not (tmp_path / "r.html").exists()


def test_without_the_shot_the_report_says_what_is_missing(run_dir, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    moved = tmp_path / "elsewhere"
    shutil.copytree(run_dir[0], moved)
    for f in ("run.json", "batch/summary.json", "smooth/summary.json"):
        doc = json.loads((moved / f).read_text())
        doc["shot_dir"] = str(tmp_path / "gone")
        if "shot_dir_abs" in doc:
            doc["shot_dir_abs"] = str(tmp_path / "gone")
        (moved / f).write_text(json.dumps(doc))
    res = _run("report", str(moved), "-o", str(tmp_path / "r.html"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "warning: shot not found" in res.stderr
    page = (tmp_path / "r.html").read_text()
    assert "shot not found" in page and "Errors against truth" not in page


def test_report_finds_the_shot_from_any_directory(run_dir, shot_dir: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # Issue 20: summary.json's shot_dir is as given (relative to where the command ran);
    # shot_dir_abs beside it lets cevkf report find the shot from anywhere else.
    for name in ("batch", "smooth"):
        doc = json.loads((run_dir[0] / name / "summary.json").read_text())
        assert doc["shot_dir_abs"] == str(shot_dir.resolve())
    out = tmp_path / "b"
    res = _run("batch", "shot", "-o", str(out), "-q", cwd=shot_dir.parent)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "summary.json").read_text())
    assert doc["shot_dir"] == "shot" and doc["shot_dir_abs"] == str(shot_dir.resolve())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = _run("report", str(out), "-o", str(tmp_path / "r.html"), "-q", cwd=elsewhere)
    assert res.returncode == 0, res.stderr
    assert "shot not found" not in res.stderr
    page = (tmp_path / "r.html").read_text()
    assert "Errors against truth" in page and "Mach: nose tap and radar" in page
    # Without shot_dir_abs (a result set of an earlier cevkf) the relative path still
    # counts from where it resolves, and only from there.
    del doc["shot_dir_abs"]
    (out / "summary.json").write_text(json.dumps(doc))
    res = _run("report", str(out), "-o", str(tmp_path / "r2.html"), "-q", cwd=elsewhere)
    assert res.returncode == 0 and "warning: shot not found (shot)" in res.stderr, res.stderr
    res = _run("report", str(out), "-o", str(tmp_path / "r3.html"), "-q", cwd=shot_dir.parent)
    assert res.returncode == 0 and "shot not found" not in res.stderr, res.stderr


def test_batch_report_flag_writes_the_page_into_the_result_set(shot_dir: Path) -> None:
    out = shot_dir.parent / "batch_with_report"
    res = _run("batch", str(shot_dir), "-o", str(out), "--report", "-q")
    assert res.returncode == 0, res.stderr
    assert (out / "report.html").is_file() and (out / "summary.json").is_file()
    assert f"report: {out}/report.html" in res.stdout
    assert str(out) in (out / "report.html").read_text()  # not the staging directory's name


def test_the_browser_detects_console_errors(tmp_path: Path) -> None:
    """The check below can fail: a page that logs to the console is caught."""
    if chromium_path() is None:
        pytest.fail("chromium is not installed (Debian: apt-get install -y chromium)")
    bad = tmp_path / "bad.html"
    bad.write_text('<html><body><script>console.error("boom")</script></body></html>')
    r = render(bad, tmp_path / "bad.png", width=400, height=300)
    assert any("boom" in c for c in r.console), r.stderr[-2000:]


def test_the_report_renders_in_a_headless_browser(run_dir) -> None:  # type: ignore[no-untyped-def]
    if chromium_path() is None:
        pytest.fail("chromium is not installed (Debian: apt-get install -y chromium)")
    import matplotlib.image as mpimg

    shot = run_dir[0] / "screenshot.png"
    r = render(run_dir[0] / "report.html", shot, width=SCREEN[0], height=SCREEN[1])
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.console == []
    assert r.size == SCREEN
    img = mpimg.imread(shot)
    assert img.shape[:2] == (SCREEN[1], SCREEN[0])
    # Not blank: the dark title bar, the white figure panels and coloured lines are there.
    assert float(img[..., :3].std()) > 0.1
    assert float(img[:60, :, :3].mean()) < 0.35  # the heading bar at the top


def test_the_pages_nees_is_the_estimators_own(run_dir, shot_dir: Path) -> None:  # type: ignore[no-untyped-def]
    """The NEES the report computes from estimates.csv (sigmas and correlations) equals the
    one of the smoother's full covariances in memory (the metric the checks use)."""
    from cevkf.pipeline.offline.smooth_job import run_smooth
    from cevkf.pipeline.quality.metrics import score_flight, truth_flight
    from cevkf.report.stats import nees
    from cevkf.shot.io import read_shot

    shot = read_shot(shot_dir)
    run = run_smooth(shot, database="default")  # what cevkf run did, with its defaults
    t = run.build.stream.epoch_t_s
    truth = pd.read_csv(shot_dir / "truth.csv")
    for name, est in (
        ("estimates.csv", run.smoothed_flight),
        ("filtered.csv", run.filtered_flight),
    ):
        table = pd.read_csv(run_dir[0] / "smooth" / name)
        np.testing.assert_array_equal(table["t_s"], t)
        want = score_flight(est.x, est.cov, truth_flight(shot, t)).nees
        np.testing.assert_allclose(nees(table, truth), want, rtol=1e-6)


def test_the_readme_main_command_runs_the_whole_job(tmp_path: Path) -> None:
    """README's first command, as written, on the bundled sample shot (in a scratch directory)."""
    root = Path(__file__).resolve().parents[2]
    readme = (root / "README.md").read_text()
    line = next(ln for ln in readme.splitlines() if "pip install -q . &&" in ln)
    command = line.split("&&")[-1].split()
    assert command[:2] == ["cevkf", "run"], line
    (tmp_path / "data").symlink_to(root / "data")
    res = _run(*command[1:], "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = tmp_path / command[command.index("-o") + 1]
    assert res.stdout.strip().splitlines()[-1] == f"report: {out.relative_to(tmp_path)}/report.html"
    page = (out / "report.html").read_text()
    assert "sim-9tap-seed2026" in page and "Mach: nose tap and radar" in page
    assert (out / "batch" / "estimates.csv").is_file() and (out / "smooth" / "nis.csv").is_file()
