"""The job file of ``raytrace batch``: a list of scenes, each rendered once or as a turntable.

    jobs:
      - scene: a.yaml                        # one image: out/000-a/image.png
      - {scene: b.yaml, turntable: {frames: 36}}   # out/001-b/frame_000.png ... frame_035.png
      - {scene: c.yaml, turntable: true, image: {width: 320}, format: exr}

Paths are relative to the job file. A job's ``turntable:`` mapping is read by the turntable's own
reader (turntables.orbit.read_settings), so it is validated as a scene's ``turntable:`` section is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..io.previews import VIDEO_FILES
from ..scene.validate import Reader, kind_of, read_yaml
from ..turntables.orbit import read_settings

FORMATS = ("png", "exr")
IMAGE_KEYS = ("width", "height", "samples")


@dataclass(frozen=True)
class Job:
    """One entry of a job file: a scene rendered once (``turntable`` None) or as a turntable
    (``turntable`` holds overrides of the scene's own ``turntable:`` section)."""

    index: int
    scene: str                                  # absolute path of the scene file
    turntable: Mapping[str, Any] | None = None
    # overrides of image.width/height/samples
    image: Mapping[str, int] = field(default_factory=dict)
    format: str | None = None                   # None: the batch's default
    key: str = ""                               # "jobs[3]", for error messages

    @property
    def name(self) -> str:
        return Path(self.scene).stem


def load_jobs(path: str | Path) -> list[Job]:
    """Read and validate a job file. Raises InputError naming the file and the key path."""
    path = Path(path)
    data = read_yaml(path)
    return jobs_from_dict(data, file=str(path), base_dir=path.parent)


def jobs_from_dict(data, file: str = "<jobs>", base_dir: str | Path = ".") -> list[Job]:
    """Validate a parsed job file. The scenes themselves are read later, job by job, so a bad
    scene fails only its own job; a bad job *file* fails before anything runs."""
    r = Reader(file)
    base_dir = Path(base_dir)
    if not isinstance(data, dict):
        r.fail("", "expected a mapping with a 'jobs' list")
    top = r.mapping(data, "", ("jobs",))
    raw = top.get("jobs")
    if raw is None:
        r.fail("jobs", "missing")
    if not isinstance(raw, list) or not raw:
        r.fail("jobs", f"expected a non-empty list, got {kind_of(raw)}")
    return [_job(r, item, i, base_dir) for i, item in enumerate(raw)]


def _job(r: Reader, item, index: int, base_dir: Path) -> Job:
    key = f"jobs[{index}]"
    if isinstance(item, str):   # "- a.yaml" is short for "- {scene: a.yaml}"
        item = {"scene": item}
    d = r.mapping(item, key, ("scene", "turntable", "image", "format"))
    if "scene" not in d:
        r.fail(f"{key}.scene", "missing")
    rel = r.text(d["scene"], f"{key}.scene")
    scene = str((base_dir / rel).resolve())
    turntable = None
    tt = d.get("turntable", False)
    if tt is True or tt is None:
        turntable = {}
    elif isinstance(tt, dict):
        turntable = read_settings(r, tt, f"{key}.turntable", extra=("video",))
        if "video" in tt:
            turntable["video"] = r.choice(tt["video"], f"{key}.turntable.video", tuple(VIDEO_FILES))
    elif tt is not False:
        r.fail(f"{key}.turntable", f"expected true, false or a mapping, got {kind_of(tt)}")
    img = r.mapping(d.get("image"), f"{key}.image", IMAGE_KEYS)
    image = {k: r.number(v, f"{key}.image.{k}", positive=True,
                         integer=True) for k, v in img.items()}
    fmt = None
    if "format" in d:
        fmt = r.choice(d["format"], f"{key}.format", FORMATS)
    return Job(index, scene, turntable, image, fmt, key)


def job_folder(job: Job, n_jobs: int) -> str:
    """``003-bunny``: the job's index, zero-padded (3 digits, or more for big batches), and the
    scene file's name."""
    digits = max(3, len(str(n_jobs - 1)))
    return f"{job.index:0{digits}d}-{job.name}"
