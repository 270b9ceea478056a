"""Regenerate the protocol corpus tests/bad_inputs/*.yaml: each file is one mutation of a valid base protocol.

Each file starts with "# REJECT: what" and "# expect: line=N field=F";
tests/integration/test_protocol_bad_inputs.py checks that loading it raises a UserError naming the file, that line
and that field. Run: python tests/bad_inputs/make_corpus.py
"""

from pathlib import Path

OUT = Path(__file__).resolve().parent
M = "  # <-- rejected"

EXP2 = """schema: phri-protocol/1
experiment: exp2
task: targets
version: 1
seed: 1
device:
  backend: sim
  can:
    interface: socketcan
    channel: can0
    bitrate: 1000000
controller:
  mpc:
    N: 30
    Nc: 20
    Nm: 2
    lam: 0.3
    u_min: -12.5
    u_max: 12.5
constraints:
  force_N: 12.5
  velocity_mps: 0.6
  acceleration_mps2: 0.3
order:
  policy: latin_square
targets:
  n_targets: 8
  radius_m: 0.06
  target_radius_m: 0.0075
  centre_radius_m: 0.006
  timeout_s: 10
procedure:
  break_s: 30
  questionnaires: [godspeed_v, comfort_continuum]
display:
  mode: window
  resolution: [1280, 800]
  pixels_per_m: 2500
  colours:
    background: "#202020"
conditions:
  - id: a
    force_scale: 0.5
  - id: b
    force_scale: 1.0
  - id: c
    force_scale: 2.0
  - id: d
    force_N: 250
"""

EXP1 = """schema: phri-protocol/1
experiment: exp1
task: pulses
version: 1
seed: 1
controller:
  mpc_enabled: false
order:
  policy: fixed
pulses:
  shape: half_sine
  pulse_s: 0.4
  interval_s: 3.0
  jitter_s: 1.0
  first_onset_s: 3.0
  directions: balanced
  n_pulses: 8
procedure:
  questionnaires: [exp1_force_rating]
stop_on:
  - instrument: exp1_force_rating
    item: force
    values: [4]
conditions:
  - id: "1"
    peak_N: 4
  - id: "2"
    peak_N: 8
  - id: "3"
    peak_N: 12
"""

# (file name, what must be rejected, base, old line, new line(s) ending with the marker where the error is)
CASES = [
    # name, what must be rejected, base, old text, new text, field named in the message, line to mark (None: marked)
    ("schema_missing", "no schema key", EXP2, "schema: phri-protocol/1\n", "", "schema", "LINE1"),
    (
        "schema_wrong",
        "unknown schema version",
        EXP2,
        "schema: phri-protocol/1",
        "schema: phri-protocol/2" + M,
        "schema",
        None,
    ),
    ("task_unknown", "task not pulses/targets", EXP2, "task: targets", "task: maze" + M, "task", None),
    (
        "task_mismatch",
        "exp2 must be the targets task",
        EXP2,
        "task: targets\n",
        "task: pulses" + M + "\npulses: {n_pulses: 4}\n",
        "task",
        None,
    ),
    (
        "experiment_bad_name",
        "experiment name with a path separator",
        EXP2,
        "experiment: exp2",
        "experiment: ../exp2" + M,
        "experiment",
        None,
    ),
    (
        "experiment_upper",
        "upper-case experiment name",
        EXP2,
        "experiment: exp2",
        "experiment: EXP2" + M,
        "experiment",
        None,
    ),
    ("version_zero", "version must be >= 1", EXP2, "version: 1", "version: 0" + M, "version", None),
    ("version_text", "version not an integer", EXP2, "version: 1", "version: one" + M, "version", None),
    ("seed_negative", "negative seed", EXP2, "seed: 1", "seed: -5" + M, "seed", None),
    ("seed_float", "non-integer seed", EXP2, "seed: 1", "seed: 1.5" + M, "seed", None),
    ("unknown_top_key", "unknown top-level key", EXP2, "seed: 1", "seed: 1\ncolour: red" + M, "colour", None),
    (
        "unknown_nested_key",
        "typo radius for radius_m",
        EXP2,
        "  radius_m: 0.06",
        "  radius: 0.06" + M,
        "targets.radius",
        "  radius: 0.06" + M,
    ),
    (
        "backend_unknown",
        "device backend not sim/can",
        EXP2,
        "  backend: sim",
        "  backend: usb" + M,
        "device.backend",
        None,
    ),
    (
        "can_bitrate",
        "not a CAN bitrate",
        EXP2,
        "    bitrate: 1000000",
        "    bitrate: 1234" + M,
        "device.can.bitrate",
        None,
    ),
    (
        "can_channel_empty",
        "empty CAN channel",
        EXP2,
        "    channel: can0",
        '    channel: ""' + M,
        "device.can.channel",
        None,
    ),
    (
        "controller_not_mapping",
        "controller is a list",
        EXP2,
        "controller:\n  mpc:\n    N: 30\n    Nc: 20\n    Nm: 2\n    lam: 0.3\n    u_min: -12.5\n    u_max: 12.5",
        "controller: [1, 2]" + M,
        "controller",
        None,
    ),
    (
        "controller_nc_gt_n",
        "control horizon Nc > prediction horizon N",
        EXP2,
        "    Nc: 20",
        "    Nc: 40" + M,
        "controller.mpc.Nc",
        None,
    ),
    ("controller_n_zero", "prediction horizon N = 0", EXP2, "    N: 30", "    N: 0" + M, "controller.mpc.N", None),
    (
        "controller_nm_gt_n",
        "minimum cost horizon Nm > N",
        EXP2,
        "    Nm: 2",
        "    Nm: 31" + M,
        "controller.mpc.Nm",
        None,
    ),
    (
        "controller_umin_gt_umax",
        "u_min > u_max",
        EXP2,
        "    u_min: -12.5",
        "    u_min: 20" + M,
        "controller.mpc.u_min",
        None,
    ),
    (
        "controller_lambda_negative",
        "negative control weight",
        EXP2,
        "    lam: 0.3",
        "    lam: -0.3" + M,
        "controller.mpc.lam",
        None,
    ),
    (
        "controller_yaml11_float",
        "1.0e4 is a string in YAML 1.1",
        EXP2,
        "    lam: 0.3",
        "    lam: 0.3\n    q: 1.0e4" + M,
        "controller.mpc.q",
        None,
    ),
    (
        "controller_unknown_key",
        "key rejected by ChainConfig.from_dict",
        EXP2,
        "controller:",
        "controller:" + M + "\n  gain_schedule: true",
        "controller",
        None,
    ),
    (
        "constraints_missing",
        "targets task without constraints",
        EXP2,
        "constraints:\n  force_N: 12.5\n  velocity_mps: 0.6\n  acceleration_mps2: 0.3\n",
        "",
        "task",
        "task: targets",
    ),
    (
        "constraints_both",
        "constraints and constraints_file both given",
        EXP2,
        "constraints:",
        "constraints_file: ok_constraints.json" + M + "\nconstraints:",
        "constraints_file",
        None,
    ),
    (
        "constraints_force_zero",
        "zero force limit",
        EXP2,
        "  force_N: 12.5",
        "  force_N: 0" + M,
        "constraints.force_N",
        None,
    ),
    (
        "constraints_velocity_negative",
        "negative velocity limit",
        EXP2,
        "  velocity_mps: 0.6",
        "  velocity_mps: -0.6" + M,
        "constraints.velocity_mps",
        None,
    ),
    (
        "constraints_missing_field",
        "constraints without acceleration_mps2",
        EXP2,
        "constraints:\n  force_N: 12.5\n  velocity_mps: 0.6\n  acceleration_mps2: 0.3",
        "constraints:" + M + "\n  force_N: 12.5\n  velocity_mps: 0.6",
        "constraints.acceleration_mps2",
        None,
    ),
    (
        "constraints_file_missing",
        "constraints_file that does not exist",
        EXP2,
        "constraints:\n  force_N: 12.5\n  velocity_mps: 0.6\n  acceleration_mps2: 0.3",
        "constraints_file: no_such_constraints.json" + M,
        "constraints_file",
        None,
    ),
    (
        "constraints_file_bad",
        "constraints_file with a negative force",
        EXP2,
        "constraints:\n  force_N: 12.5\n  velocity_mps: 0.6\n  acceleration_mps2: 0.3",
        "constraints_file: constraints_negative.yaml" + M,
        "constraints_file",
        None,
    ),
    (
        "order_policy_unknown",
        "unknown order policy",
        EXP2,
        "  policy: latin_square",
        "  policy: shuffled" + M,
        "order.policy",
        None,
    ),
    (
        "order_sequence_not_fixed",
        "a sequence with policy random",
        EXP2,
        "  policy: latin_square",
        "  policy: random\n  sequence: [a, b, c, d]",
        "order",
        "order:",
    ),
    (
        "order_sequence_not_permutation",
        "a sequence that is not a permutation",
        EXP2,
        "  policy: latin_square",
        "  policy: fixed\n  sequence: [a, b, c, c]" + M,
        "order.sequence",
        None,
    ),
    ("targets_n_one", "a single target", EXP2, "  n_targets: 8", "  n_targets: 1" + M, "targets.n_targets", None),
    (
        "targets_radius_negative",
        "negative circle radius",
        EXP2,
        "  radius_m: 0.06",
        "  radius_m: -0.06" + M,
        "targets.radius_m",
        None,
    ),
    (
        "targets_outside_workspace",
        "target circle outside the 0.15 m workspace",
        EXP2,
        "  radius_m: 0.06",
        "  radius_m: 0.2",
        "targets",
        "targets:",
    ),
    (
        "targets_overlap_centre",
        "targets overlapping the centre circle",
        EXP2,
        "  centre_radius_m: 0.006",
        "  centre_radius_m: 0.055",
        "targets",
        "targets:",
    ),
    (
        "targets_overlap_each_other",
        "neighbouring targets overlapping",
        EXP2,
        "  n_targets: 8",
        "  n_targets: 40",
        "targets",
        "targets:",
    ),
    ("targets_timeout_zero", "zero timeout", EXP2, "  timeout_s: 10", "  timeout_s: 0" + M, "targets.timeout_s", None),
    (
        "targets_first_out_of_range",
        "first_target 9 of 8 targets",
        EXP2,
        "  timeout_s: 10",
        "  timeout_s: 10\n  first_target: 9",
        "targets",
        "targets:",
    ),
    (
        "targets_direction_bad",
        "direction not cw/ccw/random",
        EXP2,
        "  timeout_s: 10",
        "  timeout_s: 10\n  direction: left" + M,
        "targets.direction",
        None,
    ),
    (
        "targets_timeout_inf",
        "infinite timeout",
        EXP2,
        "  timeout_s: 10",
        "  timeout_s: .inf" + M,
        "targets.timeout_s",
        None,
    ),
    (
        "procedure_break_negative",
        "negative break",
        EXP2,
        "  break_s: 30",
        "  break_s: -30" + M,
        "procedure.break_s",
        None,
    ),
    (
        "questionnaire_unknown",
        "no such instrument",
        EXP2,
        "  questionnaires: [godspeed_v, comfort_continuum]",
        "  questionnaires: [godspeed_v, comfort_contnuum]" + M,
        "procedure.questionnaires[1]",
        None,
    ),
    (
        "questionnaire_path",
        "a path instead of an instrument id",
        EXP2,
        "  questionnaires: [godspeed_v, comfort_continuum]",
        "  questionnaires: [../etc/passwd]" + M,
        "procedure.questionnaires[0]",
        None,
    ),
    (
        "display_mode_bad",
        "display mode not window/fullscreen",
        EXP2,
        "  mode: window",
        "  mode: kiosk" + M,
        "display.mode",
        None,
    ),
    (
        "display_resolution_small",
        "resolution below 320 px",
        EXP2,
        "  resolution: [1280, 800]",
        "  resolution: [100, 800]" + M,
        "display.resolution[0]",
        None,
    ),
    (
        "display_ppm_zero",
        "zero pixels per metre",
        EXP2,
        "  pixels_per_m: 2500",
        "  pixels_per_m: 0" + M,
        "display.pixels_per_m",
        None,
    ),
    (
        "display_colour_name",
        "colour not #rrggbb",
        EXP2,
        '    background: "#202020"',
        "    background: grey" + M,
        "display.colours.background",
        None,
    ),
    (
        "conditions_empty",
        "no conditions",
        EXP2,
        "conditions:\n  - id: a\n    force_scale: 0.5\n  - id: b\n    force_scale: 1.0\n"
        "  - id: c\n    force_scale: 2.0\n  - id: d\n    force_N: 250\n",
        "conditions: []" + M + "\n",
        "conditions",
        None,
    ),
    (
        "condition_duplicate_id",
        "repeated condition id",
        EXP2,
        "  - id: c\n",
        "  - id: b" + M + "\n",
        "conditions[2].id",
        None,
    ),
    (
        "condition_id_bad",
        "space in a condition id",
        EXP2,
        "  - id: a\n",
        "  - id: a b" + M + "\n",
        "conditions[0].id",
        None,
    ),
    (
        "condition_both_forces",
        "both force_scale and force_N",
        EXP2,
        "    force_N: 250",
        "    force_N: 250\n    force_scale: 2",
        "conditions[3]",
        "  - id: d",
    ),
    (
        "condition_no_force",
        "neither force_scale nor force_N",
        EXP2,
        "    force_scale: 0.5\n",
        "",
        "conditions[0]",
        "  - id: a",
    ),
    (
        "condition_force_negative",
        "negative absolute force",
        EXP2,
        "    force_N: 250",
        "    force_N: -250" + M,
        "conditions[3].force_N",
        None,
    ),
    (
        "condition_pulse_field_in_exp2",
        "an Exp 1 field in an Exp 2 condition",
        EXP2,
        "    force_scale: 0.5",
        "    force_scale: 0.5\n    peak_N: 4" + M,
        "conditions[0].peak_N",
        None,
    ),
    ("not_a_mapping", "a list instead of a mapping", EXP2, EXP2, "- just\n- a list\n", "(top level)", "LINE1"),
    (
        "yaml_syntax",
        "unclosed flow sequence",
        EXP2,
        "  questionnaires: [godspeed_v, comfort_continuum]",
        "  questionnaires: [godspeed_v, comfort_continuum",
        "invalid YAML",
        "ANY",
    ),
    ("yaml_tab_indent", "tab indentation", EXP2, "  n_targets: 8", "\tn_targets: 8", "invalid YAML", "ANY"),
    (
        "pulses_missing_block",
        "the pulses task without its pulses block",
        EXP1,
        "pulses:\n  shape: half_sine\n  pulse_s: 0.4\n  interval_s: 3.0\n  jitter_s: 1.0\n  first_onset_s: 3.0\n"
        "  directions: balanced\n  n_pulses: 8\n",
        "",
        "pulses",
        "LINE1",
    ),
    (
        "pulses_shape_unknown",
        "unknown pulse shape",
        EXP1,
        "  shape: half_sine",
        "  shape: square" + M,
        "pulses.shape",
        None,
    ),
    (
        "pulses_overlap",
        "interval_s - 2 jitter_s < pulse_s",
        EXP1,
        "  jitter_s: 1.0",
        "  jitter_s: 1.4",
        "pulses",
        "pulses:",
    ),
    (
        "pulses_duration_negative",
        "negative pulse duration",
        EXP1,
        "  pulse_s: 0.4",
        "  pulse_s: -0.4" + M,
        "pulses.pulse_s",
        None,
    ),
    (
        "pulses_ramp_not_trapezoid",
        "ramp_s with a half_sine shape",
        EXP1,
        "  pulse_s: 0.4",
        "  pulse_s: 0.4\n  ramp_s: 0.1",
        "pulses",
        "pulses:",
    ),
    (
        "pulses_direction_bad",
        "a direction that is not +x -x +y -y",
        EXP1,
        "  directions: balanced\n  n_pulses: 8",
        "  directions: [+x, up]" + M,
        "pulses.directions[1]",
        None,
    ),
    ("pulses_no_count", "neither n_pulses nor duration_s", EXP1, "  n_pulses: 8\n", "", "pulses", "pulses:"),
    (
        "pulses_onset_before_jitter",
        "first_onset_s < jitter_s",
        EXP1,
        "  first_onset_s: 3.0",
        "  first_onset_s: 0.5",
        "pulses",
        "pulses:",
    ),
    (
        "condition_peak_zero",
        "zero peak force",
        EXP1,
        "    peak_N: 4",
        "    peak_N: 0" + M,
        "conditions[0].peak_N",
        None,
    ),
    (
        "condition_peak_text",
        "peak force not a number",
        EXP1,
        "    peak_N: 8",
        "    peak_N: eight" + M,
        "conditions[1].peak_N",
        None,
    ),
    (
        "stop_on_unknown_item",
        "stop_on item not in the instrument",
        EXP1,
        "    item: force",
        "    item: strength" + M,
        "stop_on[0].item",
        None,
    ),
    (
        "stop_on_bad_value",
        "stop_on value 7 not a valid answer",
        EXP1,
        "    values: [4]",
        "    values: [7]" + M,
        "stop_on[0].values[0]",
        None,
    ),
    (
        "stop_on_not_administered",
        "stop_on instrument not administered",
        EXP1,
        "  - instrument: exp1_force_rating",
        "  - instrument: comfort_continuum" + M,
        "stop_on[0].instrument",
        None,
    ),
    (
        "stop_on_empty_values",
        "stop_on with no values",
        EXP1,
        "    values: [4]",
        "    values: []" + M,
        "stop_on[0].values",
        None,
    ),
]

# issue 10: the outside tester's cases (physically absurd values that used to pass, counts, YAML tricks)
BOMB = (
    "  mpc_axes: [&a0 [x, x, x, x, x, x, x, x, x, x], "
    + ", ".join(f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 7))
    + "]"
)
CASES += [
    ("tester_position_kp_huge", "position gains that chatter at +-300 N", EXP1, "  mpc_enabled: false",
     "  mpc_enabled: false\n  position:\n    kp: 1.0e+308" + M, "controller.position.kp", None),
    ("tester_position_kd_huge", "position damping 1e308", EXP1, "  mpc_enabled: false",
     "  mpc_enabled: false\n  position:\n    kd: 1.0e+308" + M, "controller.position.kd", None),
    ("tester_admittance_mass_tiny", "admittance mass 1e-300 kg", EXP1, "  mpc_enabled: false",
     "  mpc_enabled: false\n  admittance:\n    M: 1.0e-300" + M, "controller.admittance.M", None),
    ("tester_peak_huge", "Exp 1 peak force above the device maximum", EXP1, "    peak_N: 12",
     "    peak_N: 1.0e+6" + M, "conditions[2].peak_N", None),
    ("tester_peak_301", "Exp 1 peak force 301 N (device maximum 300 N)", EXP1, "    peak_N: 8",
     "    peak_N: 301" + M, "conditions[1].peak_N", None),
    ("tester_force_huge", "Exp 2 absolute force 1e6 N", EXP2, "    force_N: 250", "    force_N: 1.0e+6" + M,
     "conditions[3].force_N", None),
    ("tester_force_scale_huge", "force_scale 1e308 (an infinite bound)", EXP2, "    force_scale: 0.5",
     "    force_scale: 1.0e+308" + M, "conditions[0].force_scale", None),
    ("tester_lam_huge", "lambda 1e308 (OverflowError in the QP)", EXP2, "    lam: 0.3", "    lam: 1.0e+308" + M,
     "controller.mpc.lam", None),
    ("tester_horizon_huge", "N = 100000 (a 74.5 GiB allocation)", EXP2, "    N: 30", "    N: 100000" + M,
     "controller.mpc.N", None),
    ("tester_mpc_dt_huge", "MPC period 1e6 s (the MPC never acts)", EXP2, "    N: 30",
     "    dt: 1.0e+6" + M + "\n    N: 30", "controller.mpc.dt", None),
    ("tester_u_max_huge", "MPC force bound above the device maximum", EXP2, "    u_max: 12.5",
     "    u_max: 1000" + M, "controller.mpc.u_max", None),
    ("tester_timeout_huge", "target timeout 1e308 s", EXP2, "  timeout_s: 10", "  timeout_s: 1.0e+308" + M,
     "targets.timeout_s", None),
    ("tester_velocity_huge", "velocity bound beyond the supervisor's limit", EXP2, "  velocity_mps: 0.6",
     "  velocity_mps: 40" + M, "constraints.velocity_mps", None),
    ("tester_n_pulses_huge", "n_pulses 1000000 (750 MB to check)", EXP1, "  n_pulses: 8",
     "  n_pulses: 1000000" + M, "pulses.n_pulses", None),
    ("tester_seed_twice", "seed given twice (the last used to win)", EXP2, "seed: 1", "seed: 1\nseed: 2" + M,
     "seed", None),
    ("tester_alias_bomb_mpc_axes", "a YAML alias bomb under controller.mpc_axes", EXP2, "    u_max: 12.5",
     "    u_max: 12.5\n" + BOMB + M, "protocol", None),
]  # fmt: skip


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*.yaml"):
        old.unlink()
    for name, what, base, old, new, field, at in CASES:
        assert base.count(old) >= 1, name
        text = base.replace(old, new, 1)
        lines = text.splitlines()
        if at is None:
            line = next(i for i, ln in enumerate(lines, 1) if ln.rstrip().endswith("<-- rejected")) + 2
        elif at in ("LINE1", "ANY"):
            line = 1 if at == "LINE1" else 0
        else:
            i = lines.index(at)
            lines[i] += M
            text = "\n".join(lines) + "\n"
            line = i + 3
        where = f"line {line}" if line else "a line"
        header = (
            f"# REJECT: {what}.\n"
            f"# expect: line={line or 'any'} field={field}  (the error names this file, {where} and the field)\n"
        )
        (OUT / f"{name}.yaml").write_text(header + text, encoding="utf-8")
    (OUT / "constraints_negative.yaml").write_text(
        "# Not a protocol: a phri-constraints/1 file with a negative force, used by constraints_file_bad.\n"
        "format: phri-constraints/1\nforce_N: -12.5\nvelocity_mps: 0.6\nacceleration_mps2: 0.3\n"
        "rule: {}\nper_condition: []\n"
        "provenance: {sessions: [], software_version: 0.1.0, created: 2024-01-01, pilot: false}\n",
        encoding="utf-8",
    )
    (OUT / "ok_constraints.json").write_text(
        '{"format": "phri-constraints/1", "force_N": 12.5, "velocity_mps": 0.6, "acceleration_mps2": 0.3, '
        '"rule": {}, "per_condition": [], '
        '"provenance": {"sessions": [], "software_version": "0.1.0", "created": "2024-01-01", "pilot": false}}\n',
        encoding="utf-8",
    )
    print(len(CASES))


if __name__ == "__main__":
    main()
