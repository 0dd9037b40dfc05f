"""The report's page assembly and its statistics, on small synthetic inputs."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from cevkf.report.page import Figure, Section, Table, Text, figure_png, render_page
from cevkf.report.stats import chi2_interval, covariances, nees, residual_spectrum, running_mean


def test_page_escapes_text_and_embeds_figures() -> None:
    png = b"\x89PNG\r\n\x1a\nfake"
    table = Table(["a", "b"], [["1", "<2>"]], flagged=frozenset({(0, 1)}))
    blocks = [Figure(png, "cap <i>", "alt"), Text("x < y"), table]
    page = render_page(
        "shot <a&b>",
        [Section("Flight & such", blocks)],
        headline=[("1.0", "NIS")],
        warnings=["tap <P1> saturated"],
    )
    assert "<a&b>" not in page and "shot &lt;a&amp;b&gt;" in page
    assert "tap &lt;P1&gt; saturated" in page and "x &lt; y" in page
    assert 'class="bad">&lt;2&gt;</td>' in page
    assert 'src="data:image/png;base64,iVBORw0KGgpmYWtl"' in page
    assert re.findall(r'href="#([^"]+)"', page) == ["flight-such"]
    assert '<section id="flight-such">' in page
    assert "No warnings" not in page
    assert "No warnings" in render_page("t", [])


def test_page_without_warnings_box_and_captionless_figure() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    page = render_page("t", [Section("A", [Figure(figure_png(fig), "", "a line")])], warnings=None)
    assert 'class="warnings' not in page and "No warnings" not in page
    assert 'src="data:image/png;base64,iVBOR' in page  # a real PNG, base64
    assert "<figcaption>" not in page and 'alt="a line"' in page
    assert "http" not in page


def test_nees_rebuilds_the_covariance_from_sigmas_and_correlations() -> None:
    rng = np.random.default_rng(3)
    k = 50
    a = rng.normal(size=(k, 3, 3))
    cov = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(3)
    cov[:, 0, :] *= 0.01
    cov[:, :, 0] *= 0.01
    sig = np.sqrt(np.einsum("kii->ki", cov))
    err = rng.normal(size=(k, 3)) * sig
    t = np.linspace(0.2, 0.3, k)
    truth = pd.DataFrame({"t_s": t, "mach": 1.2 + 0 * t, "alpha_deg": 3 + 0 * t,
                          "beta_deg": -1 + 0 * t})  # fmt: skip
    est = pd.DataFrame({
        "t_s": t,
        "mach": 1.2 + err[:, 0],
        "alpha_deg": 3 + np.degrees(err[:, 1]),
        "beta_deg": -1 + np.degrees(err[:, 2]),
        "mach_sigma": sig[:, 0],
        "alpha_sigma_deg": np.degrees(sig[:, 1]),
        "beta_sigma_deg": np.degrees(sig[:, 2]),
        "mach_alpha_corr": cov[:, 0, 1] / (sig[:, 0] * sig[:, 1]),
        "mach_beta_corr": cov[:, 0, 2] / (sig[:, 0] * sig[:, 2]),
        "alpha_beta_corr": cov[:, 1, 2] / (sig[:, 1] * sig[:, 2]),
    })  # fmt: skip
    np.testing.assert_allclose(covariances(est), cov, rtol=1e-10)
    want = np.einsum("ki,kij,kj->k", err, np.linalg.inv(cov), err)
    np.testing.assert_allclose(nees(est, truth), want, rtol=1e-8)
    # Without the correlations: the diagonal NEES, the sum of squared normalised errors.
    diag = est.drop(columns=["mach_alpha_corr", "mach_beta_corr", "alpha_beta_corr"])
    np.testing.assert_allclose(nees(diag, truth), np.sum((err / sig) ** 2, axis=1), rtol=1e-8)


def test_chi2_interval_and_running_mean() -> None:
    lo, hi = chi2_interval(0.025, 0.975, np.array([3.0, 9.0]))
    # Tabulated chi-square quantiles.
    np.testing.assert_allclose(lo, [0.2158, 2.7004], atol=1e-4)
    np.testing.assert_allclose(hi, [9.3484, 19.0228], atol=1e-4)
    v = np.array([1.0, np.nan, 3.0, 5.0, 7.0])
    np.testing.assert_allclose(running_mean(v, 3), [1.0, 2.0, 4.0, 5.0, 6.0])


def test_the_spectrum_finds_a_sine_in_white_noise() -> None:
    rng = np.random.default_rng(1)
    rate = 2000.0
    t = np.arange(4000) / rate
    r = 50 * np.sin(2 * np.pi * 125.0 * t) + rng.normal(0, 10, t.shape)
    r[::97] = np.nan  # unused samples
    sp = residual_spectrum(pd.DataFrame({"t_s": t, "P0_residual_pa": r}), ["P0"])
    assert sp.rate_hz == pytest.approx(rate)
    assert sp.freq_hz[np.argmax(sp.psd_pa2_hz[0])] == pytest.approx(125.0, abs=rate / 256)
    # Parseval: the PSD integrates to the variance (here about 50²/2 + 10²).
    total = np.sum(sp.psd_pa2_hz[0]) * (sp.freq_hz[1] - sp.freq_hz[0])
    assert total == pytest.approx(50**2 / 2 + 10**2, rel=0.1)
