"""Batches: the job file, the in-process path, and a real Dask LocalCluster (2 worker
processes on 127.0.0.1, one thread each): pixel-identical frames, a worker killed mid-batch,
bad jobs next to good ones."""

import json
import logging
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

import raytrace
import raytrace.batch as batch
from raytrace.errors import SceneError

try:
    from distributed import WorkerPlugin
except ImportError:  # the cluster tests skip; the rest run
    WorkerPlugin = object

SCENE = """\
camera: {position: [0.3, 1.2, 3.0], look_at: [0, 0.4, 0], fov: 40}
image: {width: 40, height: 30, samples: 1, background: [0.05, 0.05, 0.1]}
ambient: 0.05
lights:
  - {type: directional, direction: [-0.5, -1, -0.4], shadows: true}
materials:
  shiny: {diffuse: [0.7, 0.3, 0.2], specular: 0.5, exponent: 40}
objects:
  - {shape: sphere, center: [0, 0.5, 0], radius: 0.5, subdivisions: 3, material: shiny}
  - {shape: plane, size: 6}
"""
TRI_OBJ = "v -1 0 -1\nv 1 0 -1\nv 0 1.2 0\nv 0 0 1\nf 1 2 3\nf 2 4 3\nf 4 1 3\nf 1 4 2\n"
MESH_SCENE = SCENE.replace("- {shape: plane, size: 6}", "- {mesh: tetra.obj, transform: {translate: [1, 0, 0]}}")


def read(path):
    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT))


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "raytrace", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def write_jobs(folder: Path, jobs: list, name="jobs.yaml") -> Path:
    path = folder / name
    path.write_text(json.dumps({"jobs": jobs}))   # JSON is YAML
    return path


@pytest.fixture()
def scenes(tmp_path):
    (tmp_path / "sphere.yaml").write_text(SCENE)
    (tmp_path / "tetra.obj").write_text(TRI_OBJ)
    (tmp_path / "mesh.yaml").write_text(MESH_SCENE)
    return tmp_path


def no_temp_files(folder: Path):
    return [p for p in folder.rglob("*") if ".tmp" in p.name or p.name == batch.RUN_MARKER]


# --------------------------------------------------------------------------------------------
# The job file
# --------------------------------------------------------------------------------------------

def test_job_file_paths_names_and_overrides(scenes):
    path = write_jobs(scenes, ["sphere.yaml",
                               {"scene": "mesh.yaml", "image": {"width": 20}, "format": "exr"},
                               {"scene": "sub/../sphere.yaml", "turntable": {"frames": 4, "degrees": 90}}])
    jobs = batch.load_jobs(path)
    assert [j.scene for j in jobs] == [str(scenes / "sphere.yaml"), str(scenes / "mesh.yaml"),
                                       str(scenes / "sphere.yaml")]
    assert [batch.job_folder(j, len(jobs)) for j in jobs] == ["000-sphere", "001-mesh", "002-sphere"]
    assert jobs[0].turntable is None and jobs[0].format is None and dict(jobs[0].image) == {}
    assert dict(jobs[1].image) == {"width": 20} and jobs[1].format == "exr"
    assert jobs[2].turntable == {"frames": 4, "degrees": 90.0}


@pytest.mark.parametrize("jobs, where", [
    ({"jobs": []}, "jobs: expected a non-empty list"),
    ({"job": [{"scene": "a.yaml"}]}, "job: unknown key (did you mean 'jobs'?)"),
    ({"jobs": [{"scene": "a.yaml"}, {"secne": "b.yaml"}]}, "jobs[1].secne: unknown key (did you mean 'scene'?)"),
    ({"jobs": [{"turntable": True}]}, "jobs[0].scene: missing"),
    ({"jobs": [{"scene": "a.yaml", "turntable": {"frames": 0}}]}, "jobs[0].turntable.frames: must be positive"),
    ({"jobs": [{"scene": "a.yaml", "turntable": {"frame": 3}}]}, "jobs[0].turntable.frame: unknown key"),
    ({"jobs": [{"scene": "a.yaml", "turntable": "yes"}]}, "jobs[0].turntable: expected true, false or a mapping"),
    ({"jobs": [{"scene": "a.yaml", "image": {"width": 2.5}}]}, "jobs[0].image.width: expected a whole number"),
    ({"jobs": [{"scene": "a.yaml", "format": "jpg"}]}, "jobs[0].format: expected one of png, exr"),
])
def test_bad_job_files_name_the_key(tmp_path, jobs, where):
    path = tmp_path / "jobs.yaml"
    path.write_text(json.dumps(jobs))
    with pytest.raises(SceneError) as err:
        batch.load_jobs(path)
    assert str(err.value).startswith(f"{path}: {where}")


def test_bad_job_file_through_the_cli_is_one_line_and_writes_nothing(tmp_path):
    path = write_jobs(tmp_path, [{"scene": "a.yaml", "turntable": {"degrees": 0}}])
    proc = cli("batch", path, "-o", tmp_path / "out")
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"raytrace: error: {path}: jobs[0].turntable.degrees: must not be zero"
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------
# In-process
# --------------------------------------------------------------------------------------------

def test_in_process_batch_matches_plain_renders_and_builds_each_scene_once(scenes):
    batch._CACHE.clear()
    jobs = batch.load_jobs(write_jobs(scenes, ["sphere.yaml", "mesh.yaml",
                                               {"scene": "sphere.yaml", "image": {"width": 24, "height": 18}}]))
    out = scenes / "out"
    result = batch.run_batch(jobs, out, fmt="exr", float32=True)
    assert [j.ok for j in result.jobs] == [True, True, True]
    sphere = raytrace.load_scene(scenes / "sphere.yaml")
    expect = [raytrace.render(sphere), raytrace.render(raytrace.load_scene(scenes / "mesh.yaml")),
              raytrace.render(sphere.with_image(width=24, height=18))]
    for job, image in zip(result.jobs, expect):
        assert job.frames == [str(Path(job.folder) / "image.exr")]
        np.testing.assert_array_equal(read(job.frames[0]), image)
    # jobs 0 and 2 are the same scene file with other image settings: one preparation
    assert result.builds == 2
    recorded = json.loads((out / batch.RESULT).read_text())
    assert [j["status"] for j in recorded["jobs"]] == ["done"] * 3 and recorded["frames"] == 3
    assert no_temp_files(out) == []


def test_scene_key_follows_content(scenes):
    mesh_scene = raytrace.load_scene(scenes / "mesh.yaml")
    key = batch.scene_key(mesh_scene)
    assert batch.scene_key(mesh_scene.with_image(width=7)) == key          # view settings: same
    assert batch.scene_key(raytrace.load_scene(scenes / "mesh.yaml")) == key
    st = os.stat(scenes / "tetra.obj")
    os.utime(scenes / "tetra.obj", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert batch.scene_key(mesh_scene) != key                               # mesh touched: rebuild
    key = batch.scene_key(mesh_scene)
    (scenes / "mesh.yaml").write_text(MESH_SCENE + "\n# edited\n")                # scene edited: rebuild
    assert batch.scene_key(raytrace.load_scene(scenes / "mesh.yaml")) != key


def test_in_process_needs_no_dask(scenes):
    path = write_jobs(scenes, ["sphere.yaml"])
    blocked = ("import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None; "
               "from raytrace.cli import main; sys.exit(main(sys.argv[1:]))")

    def run(*args):
        return subprocess.run([sys.executable, "-c", blocked, "batch", str(path), *map(str, args)],
                              capture_output=True, text=True, timeout=120)

    proc = run("-o", scenes / "out", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (scenes / "out" / "000-sphere" / "image.png").is_file()
    proc = run("-o", scenes / "out2", "--workers", 2)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("raytrace: error: running on a Dask cluster needs dask.distributed: "
                                   "pip install 'raytrace[distributed]'")


# --------------------------------------------------------------------------------------------
# On a real LocalCluster
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    import cloudpickle

    # the helpers below run on the workers, which cannot import this test module
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=logging.CRITICAL) as cluster:
        with distributed.Client(cluster) as c:
            yield c


def _worker_builds():
    import raytrace.batch as b

    return sum(b._CACHE.builds.values())


class _Saboteur(WorkerPlugin):
    """A Dask worker plugin (so a restarted worker gets it too): every frame written is logged
    to ``log``; the first worker to write ``after`` dies (os._exit) right after renaming it into
    place, before it can report it done; the first to reach ``during`` dies halfway through
    writing it, leaving a truncated temporary file beside it."""

    name = "raytrace-test-saboteur"

    def __init__(self, folder: str, after: str, during: str):
        self.folder, self.after, self.during = folder, after, during

    def _once(self, tag):
        try:
            os.close(os.open(os.path.join(self.folder, f"killed-{tag}"), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            return True
        except FileExistsError:
            return False

    def setup(self, worker):
        import raytrace.batch as b

        real = self.real = b.write_image

        def write(path, *args, **kwargs):
            if str(path) == self.during and self._once("during"):
                p = Path(path)
                p.parent.mkdir(parents=True, exist_ok=True)
                (p.parent / f".{p.stem}.dying.tmp{p.suffix}").write_bytes(b"\x76\x2f\x31\x01half")
                os._exit(1)
            real(path, *args, **kwargs)
            with open(os.path.join(self.folder, "writes.log"), "a") as f:
                f.write(f"{path}\n")
            if str(path) == self.after and self._once("after"):
                os._exit(1)

        b.write_image = write

    def teardown(self, worker):
        import raytrace.batch as b

        b.write_image = self.real


def test_cluster_frames_are_pixel_identical_and_scenes_built_once_per_worker(scenes, client):
    jobs = batch.load_jobs(write_jobs(scenes, ["sphere.yaml", "mesh.yaml"] * 3))
    before = sum(client.run(_worker_builds).values())
    result = batch.run_batch(jobs, scenes / "out", client=client, fmt="exr", float32=True)
    assert all(j.ok for j in result.jobs)
    expect = {"sphere": raytrace.render(raytrace.load_scene(scenes / "sphere.yaml")),
              "mesh": raytrace.render(raytrace.load_scene(scenes / "mesh.yaml"))}
    for job, spec in zip(result.jobs, jobs):
        np.testing.assert_array_equal(read(job.frames[0]), expect[spec.name])
    # 2 scenes, 2 workers: at most one build of each scene on each worker
    assert 2 <= sum(client.run(_worker_builds).values()) - before <= 4
    assert no_temp_files(scenes / "out") == []


def test_workers_killed_mid_batch_lose_no_frame(scenes, client):
    jobs = batch.load_jobs(write_jobs(scenes, ["sphere.yaml"] * 8))
    out = scenes / "out"
    frame = [str(out / batch.job_folder(j, len(jobs)) / "image.exr") for j in jobs]
    client.register_plugin(_Saboteur(str(scenes), after=frame[2], during=frame[5]), name=_Saboteur.name)
    try:
        result = batch.run_batch(jobs, out, client=client, fmt="exr", float32=True)
    finally:
        client.unregister_worker_plugin(_Saboteur.name)
    assert (scenes / "killed-after").exists() and (scenes / "killed-during").exists()
    assert all(j.ok for j in result.jobs), [j.error for j in result.jobs]
    listed = [f for j in result.jobs for f in j.frames]
    assert listed == frame
    # every frame was written exactly once: a re-run found frame 2 (and any frame its worker
    # had finished but not yet reported) complete and kept it; frame 5 was never renamed
    writes = (scenes / "writes.log").read_text().splitlines()
    assert sorted(writes) == frame, writes
    assert result.kept >= 1, result.to_dict()
    expect = raytrace.render(raytrace.load_scene(scenes / "sphere.yaml"))
    for f in listed:
        np.testing.assert_array_equal(read(f), expect)
    # the dying write's temporary file was cleaned up
    assert sorted(p.name for p in out.rglob("*") if p.is_file()) == [batch.RESULT] + ["image.exr"] * 8


def test_bad_jobs_fail_alone_on_the_cluster_through_the_cli(scenes, client):
    (scenes / "wide.yaml").write_text(SCENE.replace("fov: 40", "fov: 200"))
    (scenes / "nomesh.yaml").write_text(MESH_SCENE.replace("tetra.obj", "gone.obj"))
    path = write_jobs(scenes, ["sphere.yaml", "wide.yaml", "nomesh.yaml", "mesh.yaml"])
    out = scenes / "out"
    proc = cli("batch", path, "-o", out, "--scheduler", client.cluster.scheduler_address, "--format", "exr", "--float")
    assert proc.returncode == 1, proc.stderr
    errors = proc.stderr.strip().splitlines()
    assert errors == [
        f"raytrace: error: jobs[1] failed: {scenes / 'wide.yaml'}: camera.fov: must be below 180 degrees",
        f"raytrace: error: jobs[2] failed: {scenes / 'nomesh.yaml'}: objects[1].mesh: "
        f"mesh file not found: {scenes / 'gone.obj'}",
    ]
    recorded = json.loads((out / batch.RESULT).read_text())
    assert [j["status"] for j in recorded["jobs"]] == ["done", "failed", "failed", "done"]
    np.testing.assert_array_equal(read(out / "000-sphere" / "image.exr"),
                                  raytrace.render(raytrace.load_scene(scenes / "sphere.yaml")))
    np.testing.assert_array_equal(read(out / "003-mesh" / "image.exr"),
                                  raytrace.render(raytrace.load_scene(scenes / "mesh.yaml")))
    assert not (out / "001-wide").exists() and not list((out / "002-nomesh").glob("*"))


def test_gathered_frames_are_written_by_the_client(scenes, client):
    jobs = batch.load_jobs(write_jobs(scenes, ["mesh.yaml"]))
    result = batch.run_batch(jobs, scenes / "out", client=client, fmt="exr", float32=True, gather=True)
    assert result.jobs[0].ok
    np.testing.assert_array_equal(read(result.jobs[0].frames[0]),
                                  raytrace.render(raytrace.load_scene(scenes / "mesh.yaml")))
