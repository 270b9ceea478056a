# Not a protocol: a phri-constraints/1 file with a negative force, used by constraints_file_bad.
format: phri-constraints/1
force_N: -12.5
velocity_mps: 0.6
acceleration_mps2: 0.3
rule: {}
per_condition: []
provenance: {sessions: [], software_version: 0.1.0, created: 2024-01-01, pilot: false}
