"""Suite-wide pytest hooks.

Two things live here, both so that no test file has to know about them:

1. Under ``CI=true`` a skip is a failure. A skipped test in CI means something the suite
   needs is missing (a data file, chromium, an optional package), and a silent skip is how
   real-data tests went unrun before the data moved into ``tests/data/``. The failure message
   carries the skip reason. Expected failures (``xfail``) are not skips and are left alone.

2. The quick tier: the tests listed in ``SLOW`` get the ``slow`` marker (declared in
   pyproject.toml), so that ``make check`` (``pytest -m "not slow"``) runs the rest in under a
   minute on a 2-core machine. ``make test`` still runs everything. The list was chosen from
   ``pytest --durations=60`` on that machine (figures in the README's development section);
   add a pattern here, not a decorator in the test file, when a test grows slow.
"""

from __future__ import annotations

import fnmatch
import os

import pytest

# pytester runs the hooks below on small inner suites (tests/test_conftest_hooks.py)
pytest_plugins = ["pytester"]

# Node-id patterns (fnmatch, matched against ``item.nodeid``, which is relative to the
# repository root, e.g. "tests/test_x.py::test_y[param]"). A whole file: "tests/test_x.py::*".
# Seconds are `pytest --durations` on the shared 2-core machine under load (call + the setup
# of the module fixtures that only these tests use); about twice the CPU time.
SLOW: tuple[str, ...] = (
    # campaigns through worker processes, a dask cluster, kill -9 and Ctrl-C (20-75 s each)
    "tests/test_campaign.py::test_kill_9_then_resume_gives_the_same_campaign",
    "tests/test_campaign.py::test_dask_cluster_matches_local",
    "tests/test_campaign.py::test_ctrl_c_stops_cleanly_and_leaves_a_resumable_store",
    "tests/test_campaign.py::test_sweep_runs_a_campaign_per_point",
    "tests/test_campaign.py::test_workers_do_not_change_results",
    # 10 h covariance (24 s); Monte Carlo with range-bias states (module fixture, 18 s)
    "tests/test_filter_consistency.py::test_covariance_stays_symmetric_positive_definite_over_10_hours",
    "tests/test_filter_consistency.py::test_nees_within_chi_square_bounds_with_range_bias_states*",
    "tests/test_filter_consistency.py::test_nis_within_chi_square_bounds_per_measurement_type*",
    "tests/test_filter_consistency.py::test_no_false_alarm_and_the_jamming_is_reported",
    # the main filter's 24-run Monte Carlo (module fixture, 6 s)
    "tests/test_main_filter.py::test_monte_carlo_*",
    # reports from a campaign store and their rendering in chromium (store fixtures, 30 s)
    "tests/test_report.py::test_campaign_report_is_self_contained",
    "tests/test_report.py::test_campaign_report_renders_in_chromium",
    "tests/test_report.py::test_sweep_report_renders_in_chromium",
    "tests/test_report.py::test_report_cli",
    # six sessions of sar-mm and of paper-1h through the pipeline (5 min flights, 6 s)
    "tests/test_session_carrier.py::test_a_few_sar_mm_sessions_meet_the_millimetre_targets_and_beat_paper_1h",
    # the whole 1 h main run, twice (module fixture, 10 s)
    "tests/test_memory.py::test_main_run_without_its_observations_and_truth_gives_the_same_summary",
    "tests/test_memory.py::test_attitude_at_some_samples_equals_the_whole_attitude",
    # SLAC's GPS + GLONASS + Galileo ionosphere-free recording through the whole filter (10 s)
    "tests/test_process_multi.py::test_slac_gps_glonass_galileo_ionosphere_free_through_the_whole_filter",
    # the fused main-filter loop against the Python loop, one fault case each (~1 s each);
    # the clean case stays in the quick tier (QUICK below)
    "tests/test_main_filter_fused.py::test_fused_loop_is_bit_identical_to_the_python_loop*",
    # gravity gradient and geodetic kernels on a large grid (4.5 s); set-change offsets (1.7 s)
    "tests/test_kernels.py::test_gravity_gradient_and_geodetic_kernels_match_numpy",
    "tests/test_kernels.py::test_set_change_offsets_kernel_matches_numpy",
    # the whole filter against its numpy oracle (4 s)
    "tests/test_main_filter.py::test_whole_filter_matches_the_numpy_oracle",
    # fresh interpreters: the numba cache directory (5.5 s) and what each module imports
    # (~1 s each; one module stays in the quick tier, QUICK below)
    "tests/test_imports.py::test_kernels_are_cached_in_numba_cache_dir",
    "tests/test_imports.py::test_output_and_simulation_modules_import_light*",
    # long statistical runs of the harder world (1.5-3.5 s each)
    "tests/test_world_hard.py::test_coloured_radar_noise_sigma_and_correlation",
    "tests/test_world_hard.py::test_boresight_constant_plus_drift_statistics",
    # SAR images: the command with its figures (2.7 s), scene-wide PGA (2 s), the quadratic
    # phase error cases (1.2 s each)
    "tests/test_sar.py::test_command_writes_sar_json_and_figures",
    "tests/test_sar.py::test_scene_wide_pga_cannot_fix_an_error_that_varies_across_the_scene",
    "tests/test_sar.py::test_quadratic_phase_error_broadens_as_theory_and_pga_removes_it*",
    # the blocked GNSS simulation against the numpy oracle over a set change, jammed, L1+L2
    # (10 s; the other cases stay quick)
    "tests/test_gnss_sim.py::test_blocked_simulation_equals_the_whole_run_reference[[]set-change-jammed-dual[]]",
    # Allan deviation of the simulated oscillators (0.7 s each)
    "tests/test_gnss_sim.py::test_oscillator_allan_deviation*",
    # The quick tier had grown to ~80 s of CPU with the tests of issues 10-13 (issue 9, item 9;
    # docs/architecture.md, "make check"). Seconds below: CPU per test (setup of the module
    # fixtures only these use included) from two runs, the first with part of numba's cache
    # recompiling, so its larger figures may hold compile time:
    # the campaign page with a SAR subdirectory (the campaign store fixture, 6 s), the SAR
    # page and its rendering (the `micronav sar` fixture, 4.6 s); the main filter's handover
    # stored by a campaign (0.8 s)
    "tests/test_report.py::test_campaign_report_includes_a_sar_subdirectory",
    "tests/test_report.py::test_sar_command_writes_a_report_with_its_numbers_and_figures",
    "tests/test_report.py::test_sar_report_renders_in_chromium",
    "tests/test_campaign.py::test_campaign_of_the_main_filter_stores_its_handover_against_the_truth",
    # real-data TDCP (the whole file: 2 s per slip case, 0.8-2.7 s each other) and the
    # station twin (the whole file, 2.9 s)
    "tests/test_gnss_tdcp.py::*",
    "tests/test_gnss_twin.py::*",
    # multi-GNSS SPP on the SLAC day: the command, precise products, clock-file gaps,
    # compressed files, carrier smoothing, the GPS-only equality (0.6-1.9 s each)
    "tests/test_gnss_multi.py::test_cli_multi_gnss_prints_biases_and_writes_them",
    "tests/test_gnss_multi.py::test_slac_multi_gnss_iono_free_precise_mean_error_under_1m",
    "tests/test_gnss_multi.py::test_slac_epochs_outside_the_clock_file_are_flagged_not_guessed",
    "tests/test_gnss_multi.py::test_spp_on_compressed_files_equals_plain",
    "tests/test_gnss_multi.py::test_carrier_smoothing_keeps_the_mean_and_cuts_the_scatter",
    "tests/test_gnss_multi.py::test_gps_l1_broadcast_equals_the_gps_only_solver_bit_for_bit",
    # RINEX: the navigation round trip through georinex (2.4 s), a station hour through
    # RINEX 3 and SPP (1.1 s); the run with --rinex and --export (the whole file: its run
    # fixture 3.6 s, the command 3 s)
    "tests/test_rinex_writer.py::test_nav_round_trip_georinex",
    "tests/test_rinex3.py::test_rinex2_station_hour_through_rinex3_round_trip_and_spp",
    "tests/test_export.py::*",
    # the import set of a fresh interpreter for the CLI and the pipeline (1.8 s); PGA on a
    # weak and a strong scatterer (1 s); the hard world's budget rows (0.7 s)
    "tests/test_imports.py::test_cli_and_pipeline_import_no_heavy_library",
    "tests/test_sar.py::test_pga_needs_a_strong_scatterer",
    "tests/test_world_hard.py::test_budget_rows_and_all_equals_the_plain_run",
)

# Exact node ids that stay in the quick tier although a SLOW pattern matches them: one
# representative of a parametrised family.
QUICK: tuple[str, ...] = (
    "tests/test_main_filter_fused.py::test_fused_loop_is_bit_identical_to_the_python_loop[clean]",
    "tests/test_imports.py::test_output_and_simulation_modules_import_light[micronav.io.results]",
)


def _in_ci() -> bool:
    return os.environ.get("CI") == "true"


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        path, lineno, reason = longrepr
        return f"{reason} ({path}:{lineno + 1 if isinstance(lineno, int) else lineno})"
    return str(longrepr)


def _fail_skip(report, what: str) -> None:
    reason = _skip_reason(report)
    report.outcome = "failed"
    report.longrepr = f"{what} skipped under CI=true, which is a failure here: {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if _in_ci() and report.skipped and not hasattr(report, "wasxfail"):
        _fail_skip(report, item.nodeid)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if _in_ci() and report.skipped:
        _fail_skip(report, collector.nodeid or str(collector.path))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if is_slow(item.nodeid):
            item.add_marker(pytest.mark.slow)


def is_slow(nodeid: str) -> bool:
    """Whether the test ``nodeid`` belongs to the slow tier (``SLOW`` minus ``QUICK``)."""
    return nodeid not in QUICK and any(fnmatch.fnmatchcase(nodeid, pat) for pat in SLOW)
