"""``zspuffin reproduce``: results.json's structure, failures recorded, bad --out, and the report
rendered by a real headless Chromium (skipped where none is installed)."""

import json
import math
import os
import re
import shutil
import subprocess

import pytest

from zspuffin.app import cli
from zspuffin.app import reproduce as rp
from zspuffin.app.calibrate import load_targets
from zspuffin.vehicle.loader import read_vehicle_toml

SHORT = ["cpg-transitions", "flapping-test1", "drop"]  # a figure each for Fig. 6 and Fig. 9, and a check
DURATION = 1.0


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    results = rp.reproduce(out, scenarios=SHORT, duration=DURATION, trim_speeds=[24.0], progress=False, quiet=True)
    return out, results


def _numbers(x, path=""):
    """(path, value) of every leaf of a JSON tree."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _numbers(v, f"{path}[{i}]")
    else:
        yield path, x


def test_results_json_structure(short_run):
    out, returned = short_run
    res = json.loads((out / "results.json").read_text())
    assert {"experiments", "trim", "calibration"} <= set(res)
    assert list(res["experiments"]) == SHORT
    assert res["run"]["ok"] and res["run"]["problems"] == []
    for name, ex in res["experiments"].items():
        assert {"metrics", "measured", "status", "wall_time_s", "run_time_s", "computed_over", "table"} <= set(ex)
        assert ex["status"] == "ok", name
        assert ex["wall_time_s"] > 0 and ex["sim_time_s"] == pytest.approx(DURATION)
        assert ex["metrics"], name
        for path, v in _numbers(ex["metrics"]):
            key = path.split(".")[1].split("[")[0]
            if v is None:
                assert rp.none_meaning(key), f"{name}{path} is None without a documented meaning"
            elif isinstance(v, float):
                assert math.isfinite(v), f"{name}{path}"
        assert set(ex["table"]) <= set(ex["metrics"])
        assert set(ex["table"].values()) <= {"calibration", "prediction", "check", "unsteady"}
        st = ex["steadiness"]
        if "steady_window_s" in ex["metrics"]:  # a steady part: how steady it was
            assert {"steady", "pitch_drift_dps", "depth_drift_mps", "speed_drift_mps2"} <= set(st), name
            predictions = {k for k, v in ex["table"].items() if v in ("prediction", "unsteady")}
            assert {ex["table"][k] for k in predictions} <= {"prediction" if st["steady"] else "unsteady"}, name
        else:
            assert st is None, name
        assert (out / name / "trajectory.csv").stat().st_size > 1000
        assert json.loads((out / name / "summary.json").read_text())["metrics"] == ex["metrics"]
    # measured figures: exactly the calibration targets, nothing else
    targets, _ = load_targets()
    want = {}
    for t in targets:
        want.setdefault(t.scenario, {})[t.metric] = t.value
    for name, ex in res["experiments"].items():
        assert ex["measured"] == want.get(name, {}), name
        for metric in ex["measured"]:
            assert ex["table"][metric] == "calibration"
    assert res["experiments"]["flapping-test1"]["measured"] == {"mean_speed_mps": 0.29}
    f1 = res["experiments"]["flapping-test1"]
    assert f1["table"]["pitch_range_deg"] == ("prediction" if f1["steadiness"]["steady"] else "unsteady")
    assert res["experiments"]["drop"]["kind"] == "check"
    # trim rows
    assert len(res["trim"]) == 1 and res["trim"][0]["airspeed_mps"] == 24.0
    assert {"trimmable", "aoa_deg", "pitch_deg", "throttle", "elevator_deg"} <= set(res["trim"][0])
    # calibration: what the vehicle file records, or plainly not calibrated
    cal = res["calibration"]
    recorded = "record_fitted_to" in (read_vehicle_toml().get("calibration") or {})
    assert cal["calibrated"] is recorded
    assert cal["status"] == ("calibrated" if recorded else "not calibrated")
    by_name = {t["name"]: t for t in cal["targets"]}
    assert set(by_name) == {t.name for t in targets}  # one entry per figure fitted to
    for t in targets:
        assert (by_name[t.name]["value"], by_name[t.name]["unit"], by_name[t.name]["source"]) == (t.value, t.unit, t.source)
    f1 = by_name[next(t.name for t in targets if t.scenario == "flapping-test1")]
    assert f1["simulated"] == res["experiments"]["flapping-test1"]["metrics"]["mean_speed_mps"]
    assert f1["steady"] == res["experiments"]["flapping-test1"]["steadiness"]["steady"]
    assert not by_name[next(t.name for t in targets if t.scenario == "vectored-propulsion")]["ran"]
    # the run's context
    run = res["run"]
    assert run["machine"]["cpu_count"] >= 1 and run["versions"]["jax"] and run["date"]
    assert run["timing"]["total_s"] > 0 and run["duration_override_s"] == DURATION
    assert set(run["figures"]) == {"fig6_cpg_outputs", "fig9_swimming_attitude"}
    for rel in run["figures"].values():
        assert (out / rel).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert returned["experiments"].keys() == res["experiments"].keys()


def test_report_is_self_contained(short_run):
    out, _ = short_run
    html = (out / "report.html").read_text()
    srcs = re.findall(r'<img[^>]*\ssrc="([^"]*)"', html)
    assert len(srcs) == 2 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r'(src|href)\s*=\s*["\']?(https?:|//|file:)', html)
    for needle in (json.loads((out / "results.json").read_text())["calibration"]["status"], "Level-flight trim",
                   "flapping-test1", "mean_speed_mps", "prediction", "calibration", "Wall time", "CPUs", "JAX"):
        assert needle in html, needle


def test_failed_scenario_keeps_the_others_and_cli_exits_3(tmp_path, monkeypatch, capsys):
    real = rp.run_scenario

    def flaky(name, **kw):
        if name == "drop":
            raise RuntimeError("broken on purpose")
        return real(name, **{**kw, "duration": 0.5})

    monkeypatch.setattr(rp, "run_scenario", flaky)
    monkeypatch.setattr(rp, "default_scenarios", lambda: ["drop", "release-submerged"])
    monkeypatch.setattr(rp, "TRIM_SPEEDS", ())
    assert cli.main(["reproduce", "--out", str(tmp_path)]) == cli.EXIT_RUN_FAILED
    captured = capsys.readouterr()
    assert "zspuffin: failed: drop: error: RuntimeError: broken on purpose" in captured.err
    table = captured.out.splitlines()
    assert table[0].split() == ["experiment", "metric", "simulated", "measured", "kind"]
    assert any(ln.split()[:2] == ["release-submerged", "settle_time_s"] for ln in table)
    assert any("[error: RuntimeError" in ln for ln in table if ln.startswith("drop"))
    assert any(ln.split()[:1] == ["total"] for ln in table)
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["experiments"]["drop"]["status"].startswith("error: RuntimeError")
    assert res["experiments"]["release-submerged"]["status"] == "ok"
    assert res["experiments"]["release-submerged"]["metrics"]["submerged_volume_m3"] > 0
    assert res["run"]["ok"] is False and (tmp_path / "report.html").exists()


def test_help(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["reproduce", "--help"])
    assert e.value.code == 0 and "--out" in capsys.readouterr().out


def test_bad_out_is_one_clear_message_and_exit_2(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert cli.main(["reproduce", "--out", str(blocker / "sub"), "--quiet"]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write there" in err[0] and str(blocker / "sub") in err[0]


def test_unknown_scenario_and_blueprint_inclusion(tmp_path, monkeypatch):
    with pytest.raises(rp.ReproduceError, match="unknown scenario 'nosuch'"):
        rp.reproduce(tmp_path, scenarios=["nosuch"], progress=False, quiet=True)
    from zspuffin import scenarios

    names = rp.default_scenarios()
    assert names[:len(rp.EXPERIMENTS)] == list(rp.EXPERIMENTS)
    assert ("blueprint" in names) == ("blueprint" in scenarios.SCENARIOS)
    monkeypatch.setitem(scenarios.SCENARIOS, "blueprint", scenarios.SCENARIOS["drop"])
    assert "blueprint" in rp.default_scenarios()


# --------------------------------------------------------------------------- headless Chromium
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-extensions", "--hide-scrollbars"]
# after the load event (all images decoded or failed), the natural widths of the page's images
PROBE = ("<script>window.addEventListener('load', function () {"
         "var w = []; for (var i = 0; i < document.images.length; i++) w.push(document.images[i].naturalWidth);"
         "document.body.setAttribute('data-image-widths', w.join(','));});</script>")


def _chromium():
    for name in (os.environ.get("ZSPUFFIN_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _run_chromium(exe, profile, args):
    return subprocess.run([exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args], capture_output=True,
                          text=True, timeout=90, stdin=subprocess.DEVNULL, check=False)


@pytest.mark.skipif(_chromium() is None, reason="no Chromium found (chromium, chromium-browser, google-chrome or "
                                                "$ZSPUFFIN_CHROMIUM); on Debian: apt-get install chromium")
def test_report_renders_in_headless_chromium(short_run, tmp_path):
    out, _ = short_run
    exe = _chromium()
    report = out / "report.html"
    shot = tmp_path / "report.png"
    r = _run_chromium(exe, tmp_path / "profile1", ["--window-size=1280,3000", f"--screenshot={shot}", report.as_uri()])
    assert shot.exists(), r.stderr[-2000:]
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000  # a blank page is a few kB
    # the same page with a probe that records each image's natural width after the load event
    probe = tmp_path / "probe.html"
    probe.write_text(report.read_text().replace("</body>", PROBE + "</body>"))
    r = _run_chromium(exe, tmp_path / "profile2", ["--virtual-time-budget=10000", "--dump-dom", probe.as_uri()])
    dom = r.stdout
    assert "Level-flight trim" in dom, r.stderr[-2000:]
    m = re.search(r'data-image-widths="([^"]*)"', dom)
    assert m, "the load event never fired"
    widths = [int(w) for w in m.group(1).split(",") if w]
    assert len(widths) == 2 and all(w > 0 for w in widths), widths
