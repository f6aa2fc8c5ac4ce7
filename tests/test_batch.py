"""Batches: the job file, the in-process path, and a real Dask LocalCluster (2 worker
processes on 127.0.0.1, one thread each): pixel-identical frames, a worker killed mid-batch,
bad jobs next to good ones."""

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

import raytrace
from raytrace.distributed import jobs as batch_jobs
from raytrace.distributed import runner, tasks
from raytrace.errors import SceneError
from raytrace.io.images import OutputSettings, write_image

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
MESH_SCENE = SCENE.replace("- {shape: plane, size: 6}",
                           "- {mesh: tetra.obj, transform: {translate: [1, 0, 0]}}")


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
    return [p for p in folder.rglob("*") if ".tmp" in p.name or p.name == runner.RUN_MARKER]


# --------------------------------------------------------------------------------------------
# The job file
# --------------------------------------------------------------------------------------------

def test_job_file_paths_names_and_overrides(scenes):
    path = write_jobs(scenes, ["sphere.yaml",
                               {"scene": "mesh.yaml", "image": {"width": 20}, "format": "exr"},
                               {"scene": "sub/../sphere.yaml",
                                "turntable": {"frames": 4, "degrees": 90}}])
    jobs = batch_jobs.load_jobs(path)
    assert [j.scene for j in jobs] == [str(scenes / "sphere.yaml"), str(scenes / "mesh.yaml"),
                                       str(scenes / "sphere.yaml")]
    assert [batch_jobs.job_folder(j, len(jobs)) for j in jobs] == ["000-sphere", "001-mesh",
                                                                   "002-sphere"]
    assert jobs[0].turntable is None and jobs[0].format is None and dict(jobs[0].image) == {}
    assert dict(jobs[1].image) == {"width": 20} and jobs[1].format == "exr"
    assert jobs[2].turntable == {"frames": 4, "degrees": 90.0}


@pytest.mark.parametrize("jobs, where", [
    ({"jobs": []}, "jobs: expected a non-empty list"),
    ({"job": [{"scene": "a.yaml"}]}, "job: unknown key (did you mean 'jobs'?)"),
    ({"jobs": [{"scene": "a.yaml"}, {"secne": "b.yaml"}]},
     "jobs[1].secne: unknown key (did you mean 'scene'?)"),
    ({"jobs": [{"turntable": True}]}, "jobs[0].scene: missing"),
    ({"jobs": [{"scene": "a.yaml", "turntable": {"frames": 0}}]},
     "jobs[0].turntable.frames: must be positive"),
    ({"jobs": [{"scene": "a.yaml", "turntable": {"frame": 3}}]},
     "jobs[0].turntable.frame: unknown key"),
    ({"jobs": [{"scene": "a.yaml", "turntable": "yes"}]},
     "jobs[0].turntable: expected true, false or a mapping"),
    ({"jobs": [{"scene": "a.yaml", "image": {"width": 2.5}}]},
     "jobs[0].image.width: expected a whole number"),
    ({"jobs": [{"scene": "a.yaml", "format": "jpg"}]}, "jobs[0].format: expected one of png, exr"),
])
def test_bad_job_files_name_the_key(tmp_path, jobs, where):
    path = tmp_path / "jobs.yaml"
    path.write_text(json.dumps(jobs))
    with pytest.raises(SceneError) as err:
        batch_jobs.load_jobs(path)
    assert str(err.value).startswith(f"{path}: {where}")


@pytest.mark.parametrize("setting, value", [
    ("frames", 0), ("frames", 2.5), ("frames", "many"), ("degrees", 0), ("degrees", "full"),
    ("degrees", float("nan")), ("start_angle", float("inf")), ("light_follows", "yes"),
    ("fps", 0), ("fps", -12), ("fps", "fast"), ("fps", float("nan")), ("fps", float("inf")),
])
def test_a_jobs_turntable_is_validated_as_a_scenes_turntable_section(tmp_path, setting, value):
    """One reader for both (turntables.orbit.read_settings): a job's ``turntable:`` fails with the
    message the scene's own section gives, at its own key path. The batch's copy of the checks
    once let ``fps`` through; every setting is held to it here."""
    import yaml

    from raytrace.framing import scene_from_dict
    from raytrace.turntables.orbit import settings_from_scene

    scene = {"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
             "objects": [{"shape": "sphere"}], "turntable": {setting: value}}
    with pytest.raises(SceneError) as in_scene:
        settings_from_scene(scene_from_dict(scene, file="s.yaml"))
    assert in_scene.value.key == f"turntable.{setting}"
    path = tmp_path / "jobs.yaml"
    path.write_text(yaml.safe_dump({"jobs": [{"scene": "s.yaml", "turntable": {setting: value}}]}))
    with pytest.raises(SceneError) as in_job:
        batch_jobs.load_jobs(path)
    assert (in_job.value.key, in_job.value.message) == (f"jobs[0].turntable.{setting}",
                                                        in_scene.value.message)


# --------------------------------------------------------------------------------------------
# In-process
# --------------------------------------------------------------------------------------------

def test_in_process_batch_matches_plain_renders_and_builds_each_scene_once(scenes):
    tasks._CACHE.clear()
    jobs = batch_jobs.load_jobs(write_jobs(scenes, ["sphere.yaml", "mesh.yaml",
                                               {"scene": "sphere.yaml",
                                                "image": {"width": 24, "height": 18}}]))
    out = scenes / "out"
    result = runner.run_batch(jobs, out, fmt="exr", output=OutputSettings(float32=True))
    assert [j.ok for j in result.jobs] == [True, True, True]
    sphere = raytrace.load_scene(scenes / "sphere.yaml")
    expect = [raytrace.render(sphere), raytrace.render(raytrace.load_scene(scenes / "mesh.yaml")),
              raytrace.render(sphere.with_image(width=24, height=18))]
    for job, image in zip(result.jobs, expect, strict=True):
        assert job.frames == [str(Path(job.folder) / "image.exr")]
        np.testing.assert_array_equal(read(job.frames[0]), image)
    # jobs 0 and 2 are the same scene file with other image settings: one preparation
    assert result.builds == 2
    recorded = json.loads((out / runner.RESULT).read_text())
    assert [j["status"] for j in recorded["jobs"]] == ["done"] * 3 and recorded["frames"] == 3
    assert no_temp_files(out) == []


def turntable_frames(scene_file, **kw):
    return [image for _, image in raytrace.turntable(raytrace.load_scene(scene_file), **kw)]


def test_in_process_turntable_job_matches_raytrace_turntable(scenes):
    jobs = batch_jobs.load_jobs(write_jobs(scenes,
                                           [{"scene": "mesh.yaml",
                                             "turntable": {"frames": 3, "degrees": 90}}]))
    result = runner.run_batch(jobs, scenes / "out", fmt="exr",
                              output=OutputSettings(float32=True, exposure=1.0))
    job = result.jobs[0]
    assert job.ok and job.angles == [0.0, 30.0, 60.0]
    assert [Path(f).name for f in job.frames] == ["frame_000.exr", "frame_001.exr", "frame_002.exr"]
    for f, image in zip(job.frames, turntable_frames(scenes / "mesh.yaml", frames=3, degrees=90),
                        strict=True):
        np.testing.assert_array_equal(read(f), 2 * image)  # --exposure 1: one stop up, exactly x2


def test_temporary_files_of_dead_writers_are_removed(scenes):
    folder = scenes / "out" / "000-sphere"
    folder.mkdir(parents=True)
    orphan = folder / ".frame_001.k2x9_a.tmp.png"      # how image_io names its temporary files
    orphan.write_bytes(b"\x89PNG half")
    unrelated = [folder / ".notes.tmp.txt", folder / ".frame_009.zz.tmp.png", folder / "keep.png"]
    for f in unrelated:
        f.write_bytes(b"x")
    jobs = batch_jobs.load_jobs(write_jobs(scenes,
                                           [{"scene": "sphere.yaml", "turntable": {"frames": 2}}]))
    assert runner.run_batch(jobs, scenes / "out").jobs[0].ok
    assert not orphan.exists() and all(f.exists() for f in unrelated)


def test_scene_key_follows_content(scenes):
    def key():
        return tasks.scene_key(raytrace.load_scene(scenes / "mesh.yaml"))

    first = key()
    assert tasks.scene_key(raytrace.load_scene(scenes / "mesh.yaml").with_image(width=7)) == first
    (scenes / "mesh.yaml").write_text("# a comment changes nothing that is built\n" + MESH_SCENE)
    assert key() == first
    (scenes / "mesh.yaml").write_text(MESH_SCENE.replace("specular: 0.5", "specular: 0.4"))
    second = key()                                                          # a material: rebuild
    assert second != first
    st = os.stat(scenes / "tetra.obj")
    os.utime(scenes / "tetra.obj", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    third = key()                                                           # mesh touched: rebuild
    assert third != second
    (scenes / "tetra.mtl").write_text("newmtl x\nKd 1 0 0\n")
    assert key() != third                                                   # its .mtl: rebuild
    fourth = key()
    (scenes / "other.obj").write_text(TRI_OBJ)                             # another mesh: no
    assert key() == fourth


def test_the_command_without_dask_in_process_and_its_errors(scenes):
    """One interpreter with Dask made unimportable runs: a batch in-process, the same with
    --workers (a one-line error), and a bad job file (one line, exit 2, nothing written)."""
    good = write_jobs(scenes, ["sphere.yaml"])
    bad = write_jobs(scenes, [{"scene": "a.yaml", "turntable": {"degrees": 0}}], name="bad.yaml")
    runs = [["batch", good, "-o", scenes / "out", "--quiet"],
            ["batch", good, "-o", scenes / "out2", "--workers", 2],
            ["batch", bad, "-o", scenes / "out3"]]
    script = ("import sys, json; sys.modules['distributed'] = None; sys.modules['dask'] = None\n"
              "from raytrace.cli.main import main\n"
              "for argv in json.loads(sys.argv[1]):\n"
              "    code = main(argv); print(code, flush=True); print('--', file=sys.stderr, "
              "flush=True)\n")
    proc = subprocess.run([sys.executable, "-c", script,
                           json.dumps([[str(a) for a in r] for r in runs])],
                          capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["0", "2", "2"], proc.stderr
    errors = [e.strip() for e in proc.stderr.split("--\n")]
    assert errors[:3] == ["",
                          "raytrace: error: running on a Dask cluster needs dask.distributed: "
                          "pip install 'raytrace[distributed]'",
                          f"raytrace: error: {bad}: jobs[0].turntable.degrees: must not be zero"]
    write_image(scenes / "direct.png", raytrace.render(raytrace.load_scene(scenes / "sphere.yaml")))
    np.testing.assert_array_equal(read(scenes / "out" / "000-sphere" / "image.png"),
                                  read(scenes / "direct.png"))
    assert not (scenes / "out2").exists() and not (scenes / "out3").exists()


# --------------------------------------------------------------------------------------------
# On a real LocalCluster
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    import cloudpickle

    # the helpers below run on the workers, which cannot import this test module
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1",
                                  dashboard_address=None, silence_logs=logging.CRITICAL) as cluster:
        with distributed.Client(cluster) as c:
            yield c


def _worker_builds():
    import raytrace.distributed.tasks as t

    return sum(t._CACHE.builds.values())


class _Saboteur(WorkerPlugin):
    """A Dask worker plugin (so a restarted worker gets it too): every frame written is logged
    to ``log``; the first worker to write frame ``victim`` dies (os._exit) right after renaming
    it into place, before it can report it done."""

    name = "raytrace-test-saboteur"

    def __init__(self, folder: str, victim: str):
        self.folder, self.victim = folder, victim

    def setup(self, worker):
        import raytrace.io.images as b  # OutputSettings.write calls it

        real = self.real = b.write_image

        def write(path, *args, **kwargs):
            real(path, *args, **kwargs)
            with open(os.path.join(self.folder, "writes.log"), "a") as f:
                f.write(f"{path}\n")
            if str(path) == self.victim:
                try:
                    os.close(os.open(os.path.join(self.folder, "killed"),
                                     os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    return
                os._exit(1)

        b.write_image = write

    def teardown(self, worker):
        import raytrace.io.images as b

        b.write_image = self.real


def test_cluster_frames_are_pixel_identical_and_scenes_built_once_per_worker(scenes, client):
    jobs = batch_jobs.load_jobs(write_jobs(scenes, [
        {"scene": "sphere.yaml", "turntable": {"frames": 6, "light_follows": True}},
        "mesh.yaml", {"scene": "mesh.yaml", "turntable": {"frames": 4, "start_angle": 45}},
        "sphere.yaml"]))
    before = sum(client.run(_worker_builds).values())
    result = runner.run_batch(jobs, scenes / "out", client=client, fmt="exr",
                              output=OutputSettings(float32=True))
    assert all(j.ok for j in result.jobs), [j.error for j in result.jobs]
    expect = [turntable_frames(scenes / "sphere.yaml", frames=6, light_follows=True),
              [raytrace.render(raytrace.load_scene(scenes / "mesh.yaml"))],
              turntable_frames(scenes / "mesh.yaml", frames=4, start_angle=45),
              [raytrace.render(raytrace.load_scene(scenes / "sphere.yaml"))]]
    for job, images in zip(result.jobs, expect, strict=True):
        assert len(job.frames) == len(images)
        for f, image in zip(job.frames, images, strict=True):
            np.testing.assert_array_equal(read(f), image)
    # 2 scenes, 2 workers: at most one build of each scene on each worker, for 12 frames
    assert 2 <= sum(client.run(_worker_builds).values()) - before <= 4
    assert no_temp_files(scenes / "out") == []


def test_workers_killed_mid_batch_lose_no_frame(scenes, client):
    jobs = batch_jobs.load_jobs(write_jobs(scenes,
                                           [{"scene": "sphere.yaml", "turntable": {"frames": 8}}]))
    out = scenes / "out"
    frame = [str(out / "000-sphere" / f"frame_{i:03d}.exr") for i in range(8)]
    client.register_plugin(_Saboteur(str(scenes), victim=frame[2]), name=_Saboteur.name)
    try:
        result = runner.run_batch(jobs, out, client=client, fmt="exr",
                                  output=OutputSettings(float32=True))
    finally:
        client.unregister_worker_plugin(_Saboteur.name)
    assert (scenes / "killed").exists()         # a worker did die, right after writing frame 2
    assert all(j.ok for j in result.jobs), [j.error for j in result.jobs]
    listed = [f for j in result.jobs for f in j.frames]
    assert listed == frame
    # every frame was written exactly once: a re-run found frame 2 (and any frame its worker
    # had finished but not yet reported) complete and kept it
    writes = (scenes / "writes.log").read_text().splitlines()
    assert sorted(writes) == frame, writes
    assert result.kept >= 1, result.to_dict()
    for f, image in zip(listed, turntable_frames(scenes / "sphere.yaml", frames=8), strict=True):
        np.testing.assert_array_equal(read(f), image)
    previews = ["sheet.png", "turntable.gif"]         # a turntable job's, made by the client
    files = sorted(p.name for p in out.rglob("*") if p.is_file())
    assert files == sorted([runner.RESULT] + previews + [Path(f).name for f in frame])


def test_bad_jobs_fail_alone_on_the_cluster_through_the_command(scenes, client, capsys):
    # main() in this process: a second interpreter would spend seconds importing Dask again
    from raytrace.cli.main import main

    (scenes / "wide.yaml").write_text(SCENE.replace("fov: 40", "fov: 200"))
    (scenes / "nomesh.yaml").write_text(MESH_SCENE.replace("tetra.obj", "gone.obj"))
    path = write_jobs(scenes,
                      ["sphere.yaml", "wide.yaml",
                       {"scene": "nomesh.yaml", "turntable": {"frames": 6}},
                               "mesh.yaml"])
    out = scenes / "out"
    code = main(["batch", str(path), "-o", str(out), "--scheduler",
                 client.cluster.scheduler_address, "--format", "exr", "--float"])
    captured = capsys.readouterr()
    assert code == 1, captured.err
    errors = captured.err.strip().splitlines()
    assert errors == [
        f"raytrace: error: jobs[1] failed: {scenes / 'wide.yaml'}: camera.fov: must be below 180 "
        "degrees",
        f"raytrace: error: jobs[2] failed: {scenes / 'nomesh.yaml'}: objects[1].mesh: "
        f"mesh file not found: {scenes / 'gone.obj'}",
    ]
    recorded = json.loads((out / runner.RESULT).read_text())
    assert [j["status"] for j in recorded["jobs"]] == ["done", "failed", "failed", "done"]
    np.testing.assert_array_equal(read(out / "000-sphere" / "image.exr"),
                                  raytrace.render(raytrace.load_scene(scenes / "sphere.yaml")))
    np.testing.assert_array_equal(read(out / "003-mesh" / "image.exr"),
                                  raytrace.render(raytrace.load_scene(scenes / "mesh.yaml")))
    assert not (out / "001-wide").exists() and not list((out / "002-nomesh").glob("*"))


def test_gathered_frames_are_written_by_the_client(scenes, client):
    jobs = batch_jobs.load_jobs(write_jobs(scenes, ["mesh.yaml"]))
    result = runner.run_batch(jobs, scenes / "out", client=client, fmt="exr",
                              output=OutputSettings(float32=True), gather=True)
    assert result.jobs[0].ok
    np.testing.assert_array_equal(read(result.jobs[0].frames[0]),
                                  raytrace.render(raytrace.load_scene(scenes / "mesh.yaml")))


def test_turntable_command_on_the_cluster_matches_in_process(scenes, client):
    from raytrace.turntables import folder, orbit

    scene = raytrace.load_scene(scenes / "mesh.yaml")
    here = scenes / "here"
    folder.write_turntable(scene, here, orbit.settings_from_scene(scene, frames=3), fmt="exr",
                           output=OutputSettings(float32=True))
    out = scenes / "there"
    proc = cli("turntable", scenes / "mesh.yaml", "-o", out, "--frames", 3, "--format", "exr",
               "--float", "--scheduler", client.cluster.scheduler_address, "--quiet")
    assert proc.returncode == 0, proc.stderr
    names = [f"frame_{i:03d}.exr" for i in range(3)] + [folder.SHEET]
    for name in names:
        np.testing.assert_array_equal(read(out / name), read(here / name))
    manifest = json.loads((here / folder.MANIFEST).read_text())
    assert json.loads((out / folder.MANIFEST).read_text()) == manifest
    assert (out / folder.GIF).read_bytes() == (here / folder.GIF).read_bytes()
    assert no_temp_files(out) == []
