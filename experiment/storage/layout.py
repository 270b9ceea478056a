"""Every path of a study tree, in one place (``docs/data-layout.md``): BIDS 1.9 with the motion datatype.

A study tree is a BIDS dataset. The crash-safe recording of a session (``session.json``, the append-only event
and rating logs, the raw 1 kHz block files, ``.lock``) lives under ``sourcedata/`` -- which BIDS leaves to the
lab -- and the BIDS files of each completed condition are derived from it after the condition ends:

```
<tree>/dataset_description.json  README  participants.tsv  participants.json  .bidsignore
<tree>/sub-P07/ses-exp2/motion/sub-P07_ses-exp2_task-exp2_tracksys-haptic_run-01_{motion.tsv,motion.json,channels.tsv}
<tree>/sub-P07/ses-exp2/motion/sub-P07_ses-exp2_task-exp2_run-01_{events.tsv,events.json}
<tree>/sub-P07/ses-exp2/beh/sub-P07_ses-exp2_task-exp2_run-01_{beh.tsv,beh.json}
<tree>/sourcedata/sub-P07/ses-exp2/{session.json,events.tsv,ratings.tsv,.lock,cond-01_a.f64,cond-01_a.json,...}
```

The session label and the task label are the protocol's ``experiment`` (BIDS labels are alphanumeric, which
``experiment.storage.ids.validate_experiment_name`` enforces); ``run`` is the condition's position in the
participant's order (``cond-NN``); the participant id ``P07`` is the BIDS subject label (``sub-P07``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from experiment.storage.ids import validate_condition_id, validate_experiment_name, validate_participant_id

BIDS_VERSION = "1.9.0"
DATASET_DESCRIPTION = "dataset_description.json"
README = "README"
PARTICIPANTS_TSV = "participants.tsv"
PARTICIPANTS_JSON = "participants.json"
BIDSIGNORE = ".bidsignore"
SOURCEDATA = "sourcedata"
#: the trees of earlier versions (``phri-data/1``) had this file instead of dataset_description.json
OLD_DATASET = "dataset.json"
#: BIDS ``tracksys`` label of the haptic device's channels
TRACKSYS = "haptic"
SESSION_JSON = "session.json"
EVENTS_LOG = "events.tsv"
RATINGS_LOG = "ratings.tsv"
LOCK = ".lock"


def subject(participant: str) -> str:
    """``P07`` -> ``sub-P07`` (the BIDS subject folder and participant_id)."""
    return f"sub-{validate_participant_id(participant)}"


def participant_of(subject_label: str, where: str = "participant_id") -> str:
    """``sub-P07`` -> ``P07`` (validated)."""
    if not subject_label.startswith("sub-"):
        validate_participant_id(subject_label, where)  # raises with the usual message
    return validate_participant_id(subject_label[4:], where)


def trace_name(condition_index: int, condition_id: str, attempt: int = 1) -> str:
    """Raw trace stem name: ``cond-01_a`` (``cond-01_a-r2`` for a second attempt)."""
    validate_condition_id(condition_id)
    if not (isinstance(condition_index, int) and condition_index >= 1):
        raise ValueError(f"condition_index must be an int >= 1, got {condition_index!r}")
    return f"cond-{condition_index:02d}_{condition_id}" + (f"-r{attempt}" if attempt > 1 else "")


@dataclass(frozen=True)
class RunFiles:
    """The BIDS files of one completed condition (one run)."""

    motion_tsv: Path
    motion_json: Path
    channels_tsv: Path
    events_tsv: Path
    events_json: Path
    beh_tsv: Path
    beh_json: Path

    def all(self) -> tuple[Path, ...]:
        return (
            self.motion_json,
            self.channels_tsv,
            self.motion_tsv,
            self.events_json,
            self.events_tsv,
            self.beh_json,
            self.beh_tsv,
        )


@dataclass(frozen=True)
class Layout:
    """Paths of one study tree rooted at ``root`` (not resolved or checked here: see StudyTree.inside)."""

    root: Path

    @property
    def dataset_description(self) -> Path:
        return self.root / DATASET_DESCRIPTION

    @property
    def old_dataset(self) -> Path:
        return self.root / OLD_DATASET

    @property
    def readme(self) -> Path:
        return self.root / README

    @property
    def participants_tsv(self) -> Path:
        return self.root / PARTICIPANTS_TSV

    @property
    def participants_json(self) -> Path:
        return self.root / PARTICIPANTS_JSON

    @property
    def bidsignore(self) -> Path:
        return self.root / BIDSIGNORE

    @property
    def sourcedata(self) -> Path:
        return self.root / SOURCEDATA

    def source_session(self, participant: str, experiment: str) -> Path:
        """``sourcedata/sub-P07/ses-exp2``: the crash-safe recording of a session."""
        return self.sourcedata / subject(participant) / f"ses-{validate_experiment_name(experiment)}"

    def source_sessions(self, experiment: str) -> list[Path]:
        """Every ``sourcedata/sub-*/ses-<experiment>`` folder (sorted; names not validated here)."""
        return sorted(p for p in self.sourcedata.glob(f"sub-*/ses-{validate_experiment_name(experiment)}"))

    def bids_session(self, participant: str, experiment: str) -> Path:
        """``sub-P07/ses-exp2``: the BIDS files of a session."""
        return self.root / subject(participant) / f"ses-{validate_experiment_name(experiment)}"

    def run(self, participant: str, experiment: str, run: int) -> RunFiles:
        """The BIDS files of run ``run`` (the condition's 1-based position in the order)."""
        if not (isinstance(run, int) and 1 <= run <= 99):
            raise ValueError(f"run must be an int 1..99, got {run!r}")
        ses = self.bids_session(participant, experiment)
        task = f"{subject(participant)}_ses-{experiment}_task-{experiment}"
        base = f"{task}_run-{run:02d}"
        motion = ses / "motion" / f"{task}_tracksys-{TRACKSYS}_run-{run:02d}"  # BIDS entity order: tracksys < run
        return RunFiles(
            motion_tsv=Path(f"{motion}_motion.tsv"),
            motion_json=Path(f"{motion}_motion.json"),
            channels_tsv=Path(f"{motion}_channels.tsv"),
            events_tsv=ses / "motion" / f"{base}_events.tsv",
            events_json=ses / "motion" / f"{base}_events.json",
            beh_tsv=ses / "beh" / f"{base}_beh.tsv",
            beh_json=ses / "beh" / f"{base}_beh.json",
        )


def is_old_tree(root: Path) -> bool:
    """True for a tree written by an earlier version (``dataset.json``, no ``dataset_description.json``)."""
    return (root / OLD_DATASET).exists() and not (root / DATASET_DESCRIPTION).exists()


def channels_of(motion_tsv: Path) -> Path:
    """The ``*_channels.tsv`` beside a ``*_motion.tsv``."""
    name = motion_tsv.name
    if not name.endswith("_motion.tsv"):
        raise ValueError(f"{motion_tsv}: not a *_motion.tsv")
    return motion_tsv.with_name(name[: -len("_motion.tsv")] + "_channels.tsv")
