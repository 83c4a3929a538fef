"""Mutation check: plant one known bug at a time and show that the tests catch it.

Each entry of MUTATIONS names a file, an exact snippet of it, the buggy
replacement and the pytest selection that must fail. The repository is copied
to a temporary directory (the working tree is never touched); the selection is
first run unmutated there and must pass; then each mutation is applied alone,
its selection run with this interpreter (``sys.executable -m pytest``) and the
copy restored. A mutation is *caught* when its selection fails, *escaped* when
it passes. The exit status is 1 when any mutation escapes, errs, or its snippet
no longer matches the code (update the table when the code changes), else 0.

    python tools/mutate.py             # everything (about 10-15 min on 2 cores)
    python tools/mutate.py --check     # only check that every snippet still matches
    python tools/mutate.py --list      # the table
    python tools/mutate.py --only f1_mae --only supports_swapped

Standard library only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 900


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str
    original: str
    replacement: str
    tests: tuple[str, ...]
    what: str


OBJ = ("tests/test_objectives_known.py", "tests/test_objectives.py")
SEL = ("tests/test_selection.py",)
STOP = ("tests/test_stopping.py",)
RESUME = ("tests/test_resume_guards.py",)
SUPPORT = ("tests/test_supports.py",)
SIM = ("tests/test_force_laws.py", "tests/test_simulator.py")
RIG = "tests/test_rig_files.py"
VALIDATE_RATIO = (
    "tests/test_validate.py::test_ratios_are_dynamic_over_quasi_static_for_a_known_rate_sensitivity"
)

MUTATIONS: tuple[Mutation, ...] = (
    # ---- the nine that escaped the suite before (issue 9, section 6)
    Mutation(
        "f1_mae",
        "pedopt/objectives.py",
        "rms = np.sqrt(np.mean(err * err, axis=1))",
        "rms = np.mean(np.abs(err), axis=1)",
        OBJ,
        "f1 as a mean absolute error instead of RMS",
    ),
    Mutation(
        "f1_max_over_configurations",
        "pedopt/objectives.py",
        "f1 = np.mean(terms, axis=0)",
        "f1 = np.max(terms, axis=0)",
        OBJ,
        "f1 the max over configurations instead of the mean",
    ),
    Mutation(
        "f2_peak_unlimited",
        "pedopt/objectives.py",
        "within = result.deflection <= corridor.max_deflection_m + 1e-12",
        "within = np.isfinite(result.deflection)",
        OBJ,
        "f2's peak not limited to the corridor range",
    ),
    Mutation(
        "f2_share_of_mean",
        "pedopt/objectives.py",
        "mag.max(axis=1, keepdims=True)",
        "mag.mean(axis=1, keepdims=True)",
        OBJ,
        "f2's 10 % share measured against the mean torque",
    ),
    Mutation(
        "supports_swapped",
        "pedopt/sim/types.py",
        'MOMENT_SUPPORTS = {"proximal": 0, "distal": 1, "mean": 2}',
        'MOMENT_SUPPORTS = {"proximal": 1, "distal": 0, "mean": 2}',
        SUPPORT,
        "proximal and distal moment supports swapped (both engines)",
    ),
    Mutation(
        "segment_moment_swapped",
        "pedopt/sim/types.py",
        "per_support[..., which]",
        "per_support[..., 1 - which]",
        SUPPORT,
        "segment_moment takes the other support (numpy engine)",
    ),
    Mutation(
        "kernel_support_swapped",
        "pedopt/sim/kernel.py",
        "mo = r0 * arm[0, w]",
        "mo = r1 * arm[1, w]",
        SUPPORT,
        "the kernel's proximal estimate uses the distal support",
    ),
    Mutation(
        "kernel_one_lane_drops_a_facet",
        "pedopt/sim/kernel_contact.py",
        "for j in range(min(CHUNK, hi - f0)):",
        "for j in range(min(CHUNK - 1, hi - f0)):",
        ("tests/test_kernel_blocks.py::test_a_batch_across_blocks_equals_its_designs_alone",),
        "one design alone leaves the last facet of each facet chunk out of the contact sums",
    ),
    Mutation(
        "kernel_roller_loaded_at_axle",
        "pedopt/sim/kernel_supports.py",
        "lw = rw + roller_radius if at_contact[j] else rw",
        "lw = rw",
        ("tests/test_simulator.py::test_numba_equals_numpy",),
        "the kernel loads a sliding roller at its axle instead of its contact point",
    ),
    Mutation(
        "kernel_chain_drops_a_centripetal_term",
        "pedopt/sim/kernel_chain.py",
        "fu = m[b] * (w2 * rcg[b, 0, w] + sa[w])",
        "fu = m[b] * sa[w]",
        ("tests/test_simulator.py::test_numba_equals_numpy",),
        "the kernel leaves out each body's own centripetal force along u",
    ),
    Mutation(
        "select_weighted_sum",
        "pedopt/optimise/select.py",
        "score = np.max(Fn * np.asarray(weights), axis=1)",
        "score = np.sum(Fn * np.asarray(weights), axis=1)",
        SEL,
        "selection by weighted sum instead of max(w f)",
    ),
    Mutation(
        "select_unnormalised",
        "pedopt/optimise/select.py",
        "Fn = (F - ideal) / np.where(nadir > ideal, nadir - ideal, 1.0)",
        "Fn = F",
        SEL,
        "selection without normalising the front",
    ),
    Mutation(
        "resume_ignores_digests",
        "pedopt/optimise/driver.py",
        "changes = config_differences(stored, json.loads(json.dumps(config)))",
        "changes = [c for c in config_differences(stored, json.loads(json.dumps(config)))"
        ' if "digest" not in c]',
        RESUME,
        "resume ignores corridor and model changes",
    ),
    Mutation(
        "corridor_digest_deflection_only",
        "pedopt/rundir.py",
        "for arr in (c.deflection_mm, c.mean_Nm, c.lower_Nm, c.upper_Nm):",
        "for arr in (c.deflection_mm,):",
        RESUME,
        "the corridor digest ignores the moments",
    ),
    Mutation(
        "generation_cap_doubled",
        "pedopt/optimise/driver.py",
        "if gen >= t.max_generations:",
        "if gen >= 2 * t.max_generations:",
        STOP,
        "the generation cap doubled",
    ),
    # ---- further rules the new tests pin down
    Mutation(
        "evaluation_cap_overshoots",
        "pedopt/optimise/driver.py",
        "self.evaluator.n_evaluated + self.settings.nsga2.n_offsprings > t.max_evaluations",
        "self.evaluator.n_evaluated > t.max_evaluations",
        STOP,
        "the evaluation cap checked after, not before, a generation",
    ),
    Mutation(
        "hv_window_one_generation",
        "pedopt/optimise/driver.py",
        'old = self.history[-1 - t.window]["hypervolume"]',
        'old = self.history[-2]["hypervolume"]',
        STOP,
        "hypervolume growth judged over one generation, not the window",
    ),
    Mutation(
        "selected_is_best_f1",
        "pedopt/optimise/outputs.py",
        "row = front.iloc[chosen]",
        'row = front.iloc[int(np.argmin(front["f1"].to_numpy()))]',
        ("tests/test_selection.py::test_selected_json_holds_the_member_the_rule_picks",),
        "selected.json holds the best-f1 member, not the rule's pick",
    ),
    Mutation(
        "bench_mean_not_median",
        "pedopt/bench.py",
        "med = statistics.median(times[n])",
        "med = statistics.mean(times[n])",
        ("tests/test_bench.py",),
        "the benchmark reports the mean repeat, not the median",
    ),
    Mutation(
        "jit_cache_never_dropped",
        "pedopt/sim/jitcache.py",
        "                for f in stale:\n                    f.unlink(missing_ok=True)\n",
        "                stale = []\n",
        ("tests/test_jitcache.py",),
        "a stale compiled kernel is kept after a force-law edit",
    ),
    # ---- physics and Kriging (plate_pulls escaped test_simulator.py; test_force_laws.py has it)
    Mutation(
        "damping_not_opposing",
        "pedopt/sim/forces.py",
        "np.sign(rate) * c * np.minimum(r, rate_limit)",
        "c * np.minimum(r, rate_limit)",
        SIM,
        "restraint damping torque without the sign of the rate",
    ),
    Mutation(
        "elastic_not_mirrored",
        "pedopt/sim/forces.py",
        "return np.sign(x) * pwl_with_slopes(np.abs(x), xs, slopes, n)",
        "return pwl_with_slopes(np.abs(x), xs, slopes, n)",
        SIM,
        "restraint elastic torque not mirrored for negative angles (sign error)",
    ),
    Mutation(
        "friction_pushes",
        "pedopt/sim/forces.py",
        "return -mu * normal * slip / np.sqrt(slip * slip + v_reg * v_reg)",
        "return mu * normal * slip / np.sqrt(slip * slip + v_reg * v_reg)",
        SIM,
        "roller friction along the sliding instead of against it",
    ),
    Mutation(
        "plate_pulls",
        "pedopt/sim/forces.py",
        "return (depth > 0.0) * np.maximum(stiffness * depth + damping * rate, 0.0)",
        "return (depth > 0.0) * (stiffness * depth + damping * rate)",
        SIM,
        "roller-plate contact that can pull",
    ),
    Mutation(
        "skin_half_area",
        "pedopt/sim/forces.py",
        "return pwl_with_slopes(np.maximum(penetration, 0.0), xs, slopes, n) * area",
        "return pwl_with_slopes(np.maximum(penetration, 0.0), xs, slopes, n) * 0.5 * area",
        SIM,
        "skin facet force on half the facet area",
    ),
    Mutation(
        "kriging_loo_formula",
        "pedopt/doe.py",
        "np.column_stack([gp.alpha_ for gp in self.gps_]) / self.kinv_diag_",
        "np.column_stack([gp.alpha_ for gp in self.gps_]) / np.sqrt(self.kinv_diag_)",
        ("tests/test_doe.py",),
        "closed-form LOO residual divided by sqrt([K^-1]_ii)",
    ),
    Mutation(
        "kriging_q2_press",
        "pedopt/doe.py",
        "press = (self.loo_std_**2).sum(axis=0)",
        "press = np.abs(self.loo_std_).sum(axis=0)",
        ("tests/test_doe.py",),
        "Q^2 from absolute instead of squared LOO residuals",
    ),
    Mutation(
        "cfc_corner",
        "pedopt/filters.py",
        "wd = 2.0 * np.pi * cfc * 2.0775",
        "wd = 2.0 * np.pi * cfc * 1.25",
        ("tests/test_filters.py",),
        "CFC filter corner away from J211's 2.0775 x CFC",
    ),
    # ---- issue 20: a rig file's options, and three catches that were fragile
    Mutation(
        "sliding_roller_friction_at_axle",
        "pedopt/sim/rig.py",
        "at_contact[:] = sliding",
        "at_contact[:] = False",
        (f"{RIG}::test_sliding_roller_takes_its_friction_at_the_contact_point",),
        'roller = "sliding" takes its friction at the axle, not the contact point',
    ),
    Mutation(
        "axial_stop_gap_sign",
        "pedopt/sim/rig.py",
        'gap[i] = spec.axial_stop["gap_m"]',
        'gap[i] = -spec.axial_stop["gap_m"]',
        (
            f"{RIG}::test_axial_stop_acts_only_beyond_its_free_travel",
            f"{RIG}::test_axial_stop_arrays_hold_the_gap_at_the_stated_support",
        ),
        "the [axial_stop] gap taken with the wrong sign",
    ),
    Mutation(
        "skin_stress_5_percent_high",
        "pedopt/sim/simulate.py",
        "c_xs, c_ys = chars.skin_penetration, chars.skin_stress",
        "c_xs, c_ys = chars.skin_penetration, 1.05 * chars.skin_stress",
        (f"{RIG}::test_skin_force_is_the_characteristic_on_every_facet",),
        "the skin stress 5 % above its characteristic (both engines)",
    ),
    Mutation(
        "grip_stiffness_ignored",
        "pedopt/sim/rig.py",
        "grip_stiffness=spec.grip_stiffness,",
        "grip_stiffness=0.0,",
        (f"{RIG}::test_grip_holds_the_point_under_the_ram_with_the_files_stiffness",),
        "the rig file's grip stiffness dropped when the rig is built",
    ),
    Mutation(
        "grip_stiffness_ignored_numpy",
        "pedopt/sim/numpy_engine.py",
        "forces.axial_spring_force(x, vel_g, rig.grip_stiffness, rig.grip_damping, 0.0)",
        "forces.axial_spring_force(x, vel_g, 0.0, rig.grip_damping, 0.0)",
        (f"{RIG}::test_grip_holds_the_point_under_the_ram_with_the_files_stiffness",),
        "the numpy engine's grip without its stiffness",
    ),
    Mutation(
        "peak_ratio_inverted",
        "pedopt/validate.py",
        '"peak_ratio": pd_ / ps if ok else math.nan,',
        '"peak_ratio": ps / pd_ if ok else math.nan,',
        (VALIDATE_RATIO,),
        "validate's dynamic/static peak ratio inverted (static over dynamic)",
    ),
    Mutation(
        "stiffness_ratio_inverted",
        "pedopt/validate.py",
        '"stiffness_ratio": kd / ks if ok else math.nan,',
        '"stiffness_ratio": ks / kd if ok else math.nan,',
        (VALIDATE_RATIO,),
        "validate's dynamic/static stiffness ratio inverted",
    ),
    Mutation(
        "f2_ratio_inverted",
        "pedopt/objectives.py",
        "ratio = np.where(counted, total / safe, np.nan)",
        "ratio = np.where(counted, safe / np.where(counted, total, 1.0), np.nan)",
        ("tests/test_objectives_known.py",),
        "f2's restraint ratio inverted (elastic over dynamic torque)",
    ),
    Mutation(
        "contact_onset_at_first_sample",
        "pedopt/corridors/prepare.py",
        "at = np.nonzero(s[: crossing + 1] <= 0.0)[0]",
        "at = np.nonzero(s[: crossing + 1] <= -np.inf)[0]",
        ("tests/test_build_prepare.py::test_onset_rule_on_noisy_curves_many_seeds",),
        "contact alignment never moves the onset off the first sample",
    ),
    Mutation(
        "failure_moment_sd_ddof0",
        "pedopt/corridors/build.py",
        '"moment_sd_Nm": float(moments.std(ddof=1)),',
        '"moment_sd_Nm": float(moments.std(ddof=0)),',
        ("tests/test_build_prepare.py::test_cut_at_failure_points_and_moment_arm",),
        "the failure moments' SD in [build.failure] with ddof 0 instead of 1",
    ),
    Mutation(
        "four_point_arm_full_force_per_nose",
        "pedopt/corridors/prepare.py",
        "r1 = 0.5 * (2.0 * span - u1 - u2) / span",
        "r1 = (2.0 * span - u1 - u2) / span",
        ("tests/test_build_prepare.py::test_moment_arm_from_rig_file",),
        "the four-point moment arm with the whole force on each nose",
    ),
    Mutation(
        "time_span_without_speed",
        "pedopt/corridors/units.py",
        "travel = span * speed  # m/s x ms = mm",
        "travel = span  # m/s x ms = mm",
        ("tests/test_corridor_units_speed.py",),
        "a time corridor's span judged as if it were the travel, whatever the test speed",
    ),
    Mutation(
        "trust_units_key_ignored",
        "pedopt/corridors/format.py",
        'trust=bool(meta.get("trust_units", False)),',
        "trust=False,",
        ("tests/test_corridor_units_speed.py",),
        "a stored corridor's trust_units = true ignored on loading",
    ),
    # ---- issue 22: the test as it was run
    Mutation(
        "cfc_scipy_default_padding",
        "pedopt/filters.py",
        "return np.moveaxis(backward[..., ::-1][..., :n], -1, axis)",
        'return np.moveaxis(__import__("scipy.signal").signal.filtfilt(b, a, x), -1, axis)',
        ("tests/test_filters_padding.py",),
        "the CFC filter back on scipy's 9-sample odd padding (a fast rise starts below zero)",
    ),
    Mutation(
        "cfc_no_end_padding",
        "pedopt/filters.py",
        "m = int(min(n - 1, np.ceil(END_PAD_TIME_CONSTANTS * time_constant_samples(a))))",
        "m = 0",
        ("tests/test_filters_padding.py::test_end_follows_the_trend",),
        "the CFC filter's record not extended past its end (a rising end filtered low)",
    ),
    Mutation(
        "histories_filtered_channel_raw",
        "pedopt/cli/simulate.py",
        "filtered = corridor_channel(result, corridor, cfc)[1]",
        "filtered = corridor_channel(result, corridor, 0.0)[1]",
        (
            f"{RIG}::test_simulate_out_holds_the_filtered_channel_f1_compares",
            f"{RIG}::test_a_force_rigs_histories_hold_the_filtered_force_beside_its_raw_one",
        ),
        "simulate --out labels the raw channel as the filtered one f1 compares",
    ),
    Mutation(
        "output_interval_ignores_duration",
        "pedopt/sim/simulate.py",
        "if duration_s / MIN_CORRIDOR_SAMPLES >= ceiling_s:",
        "if True:",
        (f"{RIG}::test_a_short_test_is_sampled_at_least_200_times_over_its_corridor",),
        "a short test sampled at the default 1e-4 s (five samples to a 6 m/s fracture)",
    ),
    Mutation(
        "motion_table_speed_unchecked",
        "pedopt/sim/rig.py",
        "if speed[fastest] > SPEED_M_S[1]:",
        "if False:",
        ("tests/test_rig_motion_file.py",),
        "a motion table written in seconds read as milliseconds without a word",
    ),
    Mutation(
        "stiffness_not_times_angle",
        "pedopt/model/space.py",
        "second = np.where(stiff, second * block[:, :, : self.n_free], second)",
        "second = np.where(stiff, second, second)",
        (
            "tests/test_study_objectives.py::"
            "test_stiffness_bounds_round_trip_and_every_sampled_design_is_valid",
        ),
        "a restraint stiffness variable decoded as a moment increment (not x the angle)",
    ),
    Mutation(
        "schreiber_named_for_every_segment",
        "pedopt/study.py",
        "if self.segment in SEGMENTS and settings.target_ratio == SCHREIBER_RATIO:",
        "if settings.target_ratio == SCHREIBER_RATIO:",
        (
            "tests/test_study_objectives.py::test_a_profile_target_on_a_femur_is_not_called_schreibers",
        ),
        "Schreiber et al.'s whole-leg ratio credited to a femur study's profile target",
    ),
    # ---- issue 22: numerics version and raw-looking curves
    Mutation(
        "resume_across_numerics",
        "pedopt/numerics.py",
        '    if made == NUMERICS_VERSION:\n        return None\n    return (\n        f"refusing',
        '    if True:\n        return None\n    return (\n        f"refusing',
        ("tests/test_resume_guards.py::test_resume_across_numerics_is_refused",),
        "a run of other numerics resumed, mixing two computations of f1 in one front",
    ),
    Mutation(
        "raw_offset_hint_silent",
        "pedopt/corridors/prepare.py",
        "        if offset:\n",
        "        if False:\n",
        (
            "tests/test_build_prepare.py::test_raw_looking_curves_name_the_option_that_prepares_them",
        ),
        "raw records with a pre-contact offset built as given without a word",
    ),
    # ---- issue 23: scaling a model and its rig to a subject
    Mutation(
        "scaled_inertia_as_mass",
        "pedopt/similitude.py",
        '"inertia": 5,  # mass x length^2',
        '"inertia": 3,  # mass x length^2',
        (
            "tests/test_scaling.py::test_a_scaled_femur_simulates_the_reference_curve_mapped_by_the_laws",
        ),
        "inertias scaled by lambda^3 (as masses) instead of lambda^5",
    ),
    Mutation(
        "scaled_rotational_damping_as_moment",
        "pedopt/similitude.py",
        '"rotational_damping": 4,',
        '"rotational_damping": 3,',
        (
            "tests/test_scaling.py::test_a_scaled_femur_simulates_the_reference_curve_mapped_by_the_laws",
        ),
        "restraint damping (Nm s/rad) scaled by lambda^3 (as moments) instead of lambda^4",
    ),
    Mutation(
        "scaled_rig_keeps_default_stiffness",
        "pedopt/sim/rig_scaling.py",
        'body["supports"] = {**_dimensional_defaults(spec), **body["supports"]}',
        'body["supports"] = dict(body["supports"])',
        (
            "tests/test_scaling.py::test_a_scaled_femur_simulates_the_reference_curve_mapped_by_the_laws",
        ),
        "support stiffness and damping left to the reader's unscaled defaults in a scaled rig",
    ),
    Mutation(
        "scaled_skin_penetration_kept",
        "pedopt/model/scaling.py",
        '"skin.last_point": ("length", "stress"),',
        '"skin.last_point": ("angle", "stress"),',
        ("tests/test_scaling.py::test_the_scaled_file_states_its_rules_and_carries_scaled_from",),
        "the skin's fixed last penetration kept instead of scaled by lambda",
    ),
    Mutation(
        "scaling_basis_mass_as_length",
        "pedopt/similitude.py",
        'return ratio ** (1.0 / 3.0) if self.basis == "mass" else ratio',
        "return ratio",
        ("tests/test_scaling.py::test_a_given_reference_replaces_the_model_s_own",),
        "lambda_L taken as the mass ratio itself instead of its cube root",
    ),
    # ---- issue 23: identifiability per specimen (pedopt uncertainty of a population run)
    Mutation(
        "population_tighter_or_equal",
        "pedopt/uncertainty/population.py",
        'row["specimens_tighter"] = int(np.sum(finite < reference))',
        'row["specimens_tighter"] = int(np.sum(finite <= reference))',
        (
            "tests/test_uncertainty_population.py::"
            "test_tighter_means_strictly_narrower_and_undetermined_specimens_are_not_counted",
        ),
        "a specimen as wide as the corridor fit counted as tighter",
    ),
    Mutation(
        "population_undetermined_counted_identified",
        "pedopt/uncertainty/population.py",
        '"specimens_identified": int((specimens["identified"] == "yes").sum()),',
        '"specimens_identified": int((specimens["identified"] != "no").sum()),',
        (
            "tests/test_uncertainty_population.py::"
            "test_tighter_means_strictly_narrower_and_undetermined_specimens_are_not_counted",
        ),
        "an undetermined verdict counted as a specimen identifying the variable",
    ),
    Mutation(
        "population_corridor_among_specimens",
        "pedopt/uncertainty/population.py",
        'specimens = rows_v[rows_v["member"] != CORRIDOR]',
        "specimens = rows_v",
        (
            "tests/test_uncertainty_population.py::"
            "test_tighter_means_strictly_narrower_and_undetermined_specimens_are_not_counted",
        ),
        "the corridor fit counted as one more specimen",
    ),
    Mutation(
        "population_resume_redoes_finished",
        "pedopt/uncertainty/population.py",
        "if resume and finished(member.run):",
        "if False:",
        (
            "tests/test_uncertainty_population.py::"
            "test_resume_keeps_finished_members_and_resumes_an_interrupted_one",
        ),
        "a resumed population analysis rewrites its finished members' files",
    ),
    Mutation(
        "population_missing_member_crashes",
        "pedopt/uncertainty/population.py",
        "except (UserError, FileNotFoundError, NotADirectoryError) as exc:",
        "except UserError as exc:",
        (
            "tests/test_uncertainty_population.py::"
            "test_a_member_without_a_run_is_reported_in_one_line_not_a_crash",
        ),
        "a specimen with no run folder ends the population's analysis",
    ),
    # ---- issue 23: the population figure and report
    Mutation(
        "population_figure_in_specimen_units",
        "pedopt/population/plots.py",
        'ref = [f"{n}_ref" for n in names]',
        "ref = list(names)",
        (
            "tests/test_population_report.py::"
            "test_the_figure_draws_back_scaled_values_in_the_reference_bounds",
        ),
        "the population figure compares specimens in their own scaled units, not the reference's",
    ),
    Mutation(
        "population_bounds_not_scaled_back",
        "pedopt/population/plots.py",
        "if member != CORRIDOR_RUN:",
        "if False:",
        (
            "tests/test_population_report.py::"
            "test_without_a_corridor_fit_the_bounds_are_a_specimens_scaled_back",
        ),
        "a specimen's scaled bounds taken for the reference subject's",
    ),
    Mutation(
        "population_failed_specimen_unsaid",
        "pedopt/report.py",
        "if isinstance(why, str)]\n    if not missing:",
        "if isinstance(why, str)]\n    if True:",
        ("tests/test_population_report.py::test_a_failed_specimen_still_renders_and_says_so",),
        "a specimen whose calibration failed silently left out of the population report",
    ),
    # ---- issue 23: per-specimen calibration (pedopt/population)
    Mutation(
        "population_size_unchecked",
        "pedopt/population/inputs.py",
        "            subject_scale(study.model, **sizes[sid])\n",
        "            pass\n",
        (
            "tests/test_population_inputs.py::"
            "test_a_mass_in_grams_is_refused_before_anything_is_written",
        ),
        "a specimen's mass in grams is found only after other specimens' inputs are written",
    ),
    Mutation(
        "population_band_from_mean_not_peak",
        "pedopt/population/inputs.py",
        "    half = uncertainty * float(np.max(np.abs(gy)))\n",
        "    half = uncertainty * float(np.mean(np.abs(gy)))\n",
        (
            "tests/test_population.py::test_each_specimen_corridor_is_its_curve_with_the_stated_band",
        ),
        "the specimen's band taken from its mean instead of its peak",
    ),
    # ---- issue 24: the second-order step (numerics version 3) and dt = "auto"
    Mutation(
        "leapfrog_velocity_lagged",
        "pedopt/sim/kernel.py",
        "                ve[j, w] = v[j, w] + half * acc[j, w]\n",
        "                ve[j, w] = v[j, w]\n",
        ("tests/test_simulator.py::test_numba_equals_numpy[leg_default_stop]",),
        "the compiled step's forces see the half step's velocity (first order again)",
    ),
    Mutation(
        "implicit_damping_dropped",
        "pedopt/sim/kernel_chain.py",
        "            hc = h * ct[k, w]\n",
        "            hc = 0.0 * ct[k, w]\n",
        ("tests/test_simulator.py::test_numba_equals_numpy[four_point]",),
        "the joints' damping explicit again in the compiled step (unstable on light sections)",
    ),
    Mutation(
        "damping_midpoint_missing",
        "pedopt/sim/kernel_chain.py",
        "            dm[k, w] += ct[k, w] * h * (acc[3 + k, w] - acc[2 + k, w])\n",
        "            dm[k, w] += 0.0\n",
        ("tests/test_simulator.py::test_numba_equals_numpy[leg_default_stop]",),
        "the recorded damping torque is the half step's, not the implicit midpoint's",
    ),
    Mutation(
        "numpy_velocity_lagged",
        "pedopt/sim/numpy_engine.py",
        "    v = v_half if acc_prev is None else v_half + h * acc_prev\n",
        "    v = v_half\n",
        ("tests/test_model_spec.py::test_page_equations_reproduce_the_simulation",),
        "the reference engine's forces see the half step's velocity, against the spec",
    ),
    Mutation(
        "auto_step_ignores_speed",
        "pedopt/sim/simulate.py",
        "        np.ceil(max_speed_m_s * interval_s / AUTO_TRAVEL_PER_STEP_M - 1e-9),\n",
        "        1.0,\n",
        ("tests/test_auto_step.py",),
        'dt = "auto" ignores the impactor\'s speed (50 um a step not kept at 5 m/s)',
    ),
)


def _copy_repository(dest: Path) -> Path:
    ignore = shutil.ignore_patterns(
        ".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", "*.egg-info", "runs"
    )
    shutil.copytree(ROOT, dest, ignore=ignore)
    (dest / "runs").mkdir(exist_ok=True)
    return dest


def _env(copy: Path, numba_cache: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy)  # the copy's pedopt, in subprocesses of the tests too
    env["NUMBA_CACHE_DIR"] = str(numba_cache)
    env.pop("PEDOPT_CONFIGS", None)
    return env


def _pytest(copy: Path, env: dict[str, str], tests: tuple[str, ...]) -> tuple[int, float, str]:
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-rfE", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        out = subprocess.run(
            cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=TIMEOUT_S, check=False
        )
    except subprocess.TimeoutExpired:
        return -1, time.perf_counter() - t0, f"timed out after {TIMEOUT_S} s"
    lines = (out.stdout + out.stderr).strip().splitlines()
    failed = [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
    summary = (failed or lines or [""])[0 if failed else -1]
    return out.returncode, time.perf_counter() - t0, summary[:110]


def _matches(root: Path, m: Mutation) -> str:
    """'' when the snippet occurs exactly once in the file, else what is wrong."""
    path = root / m.path
    if not path.is_file():
        return f"{m.path} does not exist"
    n = path.read_text().count(m.original)
    return "" if n == 1 else f"snippet found {n} times in {m.path} (expected once)"


def _selected(names: list[str] | None) -> list[Mutation]:
    if not names:
        return list(MUTATIONS)
    known = {m.name: m for m in MUTATIONS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"unknown mutation(s) {', '.join(unknown)}; see --list")
    return [known[n] for n in names]


def _table(rows: list[tuple[str, str, str, str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", metavar="NAME", help="run just this mutation")
    parser.add_argument("--list", action="store_true", help="print the table and exit")
    parser.add_argument("--check", action="store_true", help="only check the snippets match")
    args = parser.parse_args(argv)
    mutations = _selected(args.only)

    if args.list:
        for m in mutations:
            print(f"{m.name:34s} {m.path:28s} {m.what}")
        return 0
    stale = {m.name: why for m in mutations if (why := _matches(ROOT, m))}
    for name, why in stale.items():
        print(f"STALE {name}: {why}")
    if args.check:
        print(f"{len(mutations) - len(stale)} of {len(mutations)} snippets match")
        return 1 if stale else 0

    with tempfile.TemporaryDirectory(prefix="pedopt-mutate-") as tmp:
        copy = _copy_repository(Path(tmp) / "repo")
        env = _env(copy, Path(tmp) / "numba-cache")
        probe = subprocess.run(
            [sys.executable, "-c", "import pedopt; print(pedopt.__file__)"],
            cwd=copy,
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
        if not probe.stdout.strip().startswith(str(copy)):
            print(f"the copy's pedopt is not the one imported: {probe.stdout}{probe.stderr}")
            return 1
        runnable = [m for m in mutations if m.name not in stale]
        selection = tuple(dict.fromkeys(t for m in runnable for t in m.tests))
        print(f"baseline: {len(selection)} test selections on the unmutated copy ...", flush=True)
        rc, seconds, last = _pytest(copy, env, selection)
        print(f"baseline: exit {rc} in {seconds:.0f} s: {last}", flush=True)
        if rc != 0:
            print("the unmutated tests must pass first; nothing was mutated")
            return 1

        rows = [("mutation", "result", "time", "first failing test (or last line)")]
        bad = 0
        for m in mutations:
            if m.name in stale:
                rows.append((m.name, "STALE", "-", stale[m.name]))
                bad += 1
                continue
            path = copy / m.path
            text = path.read_text()
            path.write_text(text.replace(m.original, m.replacement))
            try:
                rc, seconds, last = _pytest(copy, env, m.tests)
            finally:
                path.write_text(text)
            result = {1: "caught", 0: "ESCAPED", -1: "caught (timeout)"}.get(rc, f"ERROR rc={rc}")
            bad += result not in ("caught", "caught (timeout)")
            rows.append((m.name, result, f"{seconds:.0f} s", last))
            print(f"{m.name}: {result} ({seconds:.0f} s)", flush=True)
    print()
    print(_table(rows))
    caught = sum(r[1].startswith("caught") for r in rows[1:])
    print(f"\n{caught} of {len(mutations)} mutations caught")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
