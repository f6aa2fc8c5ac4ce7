"""Every number users depend on, in one place, with where it comes from.

Nothing else in the package hard-codes a default, a tolerance or an offset; the scene loader,
the renderer, the image writers and the tests all read them from here.
"""

# --- Scene defaults (the scene-format contract: docs/scene-format.md) ------------------
DEFAULT_WIDTH = 640
DEFAULT_HEIGHT = 480
DEFAULT_SAMPLES = 1
DEFAULT_BACKGROUND = (0.0, 0.0, 0.0)
DEFAULT_AMBIENT = (0.0, 0.0, 0.0)
DEFAULT_FOV_DEGREES = 45.0          # vertical field of view
DEFAULT_UP = (0.0, 1.0, 0.0)
DEFAULT_LIGHT_COLOR = (1.0, 1.0, 1.0)
DEFAULT_DIFFUSE = (0.8, 0.8, 0.8)   # c_r of the default grey material
DEFAULT_EXPONENT = 32.0             # Phong/Blinn-Phong p
DEFAULT_SPHERE_SUBDIVISIONS = 5     # icosphere: 20 * 4**5 = 20,480 triangles
DEFAULT_PLANE_SIZE = 10.0
DEFAULT_BOX_SIZE = 1.0
DEFAULT_SPOT_OUTER_DEGREES = 30.0   # spot cone half-angle where the light reaches 0
DEFAULT_SPOT_INNER_DEGREES = 25.0   # half-angle inside which the spot is at full strength
# Gooch cool-to-warm shading (Gooch, Gooch, Shirley & Cohen, "A Non-Photorealistic Lighting
# Model for Automatic Technical Illustration", SIGGRAPH 1998, section 4.2): k_blue = (0, 0, b),
# k_yellow = (y, y, 0) with b = y = 0.4, alpha = 0.2, beta = 0.6, the values of the paper's figures.
DEFAULT_GOOCH_COOL = (0.0, 0.0, 0.4)
DEFAULT_GOOCH_WARM = (0.4, 0.4, 0.0)
DEFAULT_GOOCH_ALPHA = 0.2
DEFAULT_GOOCH_BETA = 0.6
DEFAULT_SILHOUETTE_COLOR = (0.0, 0.0, 0.0)

# --- A camera without a position, and a mesh file as the scene (scene.py) ---------------------
FRAMING_MARGIN = 1.15               # the bounding sphere fills 1/1.15 of the shorter half-view: a small border
FRAMING_AZIMUTH_DEGREES = 35.0      # three-quarter view: the front and the right side both seen
FRAMING_ELEVATION_DEGREES = 25.0    # from above, so the top and the ground's shadow show
MESH_SCENE_FOV_DEGREES = 30.0       # VTK's (f3d's, ParaView's) default view angle: little perspective distortion
MESH_SCENE_BACKGROUND = (0.18, 0.18, 0.18)   # mid grey, so a black or white object stays visible
MESH_SCENE_AMBIENT = (0.08, 0.08, 0.08)      # keeps the sides facing away from both lights readable
# Lights of a mesh scene, as (right, up, back) in the camera's frame (unit: normalised): the key
# above and to the left, casting shadows, the fill from the right at a third of its strength.
MESH_SCENE_KEY_LIGHT = ((-0.5, 1.0, 0.5), 0.85)
MESH_SCENE_FILL_LIGHT = ((0.8, 0.2, 0.4), 0.3)
MESH_SCENE_GROUND_DIFFUSE = (0.5, 0.5, 0.5)
# The ground plane's side in bounding-sphere radii: its far edge is beyond the top of the view.
MESH_SCENE_GROUND_SIZE = 200.0
# The ground sits this many radii below the object's lowest point: clear of a flat base's faces.
MESH_SCENE_GROUND_GAP = 1e-4

# --- Sampling --------------------------------------------------------------------------------
# Seed of the per-pixel jitter hash. Fixed so the same scene gives the same image on every run
# and with any thread count (the jitter of a sample depends only on its pixel, index and seed).
SAMPLE_SEED = 0x5EED_1234

# Adaptive supersampling (sampling.py): a pixel whose centre sample is off the line through two
# opposite neighbours by d > ADAPTIVE_CONTRAST (per channel, display-encoded: clamped, ^(1/2.2))
# gets k x k stratified samples, k = sqrt(N) (d / ADAPTIVE_FULL_CONTRAST)^ADAPTIVE_EXPONENT
# rounded, between min(ADAPTIVE_MIN_SIDE, sqrt(N)) and 2 sqrt(N) (N = the scene's samples).
# The exponent 2/5 minimises rays for a given squared error if an edge pixel's squared error
# falls like d^2 / k^3 (stratified samples: about k of the k^2 strata straddle the edge).
# Measured by tools/tune_adaptive.py (each pixel's error at 1-64 samples against the truth or a
# 256-sample reference, on the closed-form sphere at 200x150 and the bunny showcase at 640x480
# and 240x180; "refine rays" = rays of the refinement at the N that gives uniform 16's RMSE,
# as a fraction of uniform 16's):
# - 94-98% of the centre pass's squared error is in the 2-6% of pixels with d > 64/255, so
#   those get more than N samples and weak edges fewer.
# - ADAPTIVE_MIN_SIDE 3: on weak contrast 2x2 jittered samples are worse than the centre sample
#   alone (bunny 640x480, d = 4-8/255: 2.2e-5 against 4.7e-6 squared error per pixel); with
#   1 or 2 the bunny needs N = 17 instead of 14 at 640x480, 21 instead of 17 at 240x180.
# - ADAPTIVE_CONTRAST 8/255: 16/255 and 24/255 reach uniform 16's RMSE with fewer rays (bunny
#   640x480: 0.033 and 0.029 against 0.046; 240x180: 0.137, 0.118 against 0.158; sphere alike)
#   but a higher mean FLIP (bunny at N = 16: 1.36x and 1.44x uniform 16's against 1.25x; 4/255:
#   1.17x for 0.071 of the rays): 8/255 is the compromise. 32/255 needs more rays on the bunny.
# - ADAPTIVE_FULL_CONTRAST 96/255 only scales N (64/255 and 128/255 need about the same rays
#   at equal error): at 96/255 adaptive N has about uniform N's RMSE on the bunny (640x480:
#   0.92x at N = 16, 240x180: 1.01x) and less on the sphere (0.77x).
# - ADAPTIVE_GROW 0: refining the pixels next to refined ones (the old rule, when every refined
#   pixel got N) costs 0.083 instead of 0.046 of the rays on the bunny at 640x480, 0.067
#   instead of 0.040 on the sphere; it pays only at 240x180 (0.206 of the rays at N = 14, but
#   still more than without).
ADAPTIVE_CONTRAST = 8.0 / 255.0
ADAPTIVE_FULL_CONTRAST = 96.0 / 255.0
ADAPTIVE_EXPONENT = 0.4
ADAPTIVE_MIN_SIDE = 3
ADAPTIVE_GROW = 0

# The truth images of the accuracy tests and benchmark (analytic.truth_render): 256 stratified
# samples (16x16) in every pixel, 1024 (32x32) in pixels with an edge in them. On smooth shading
# the jittered estimate's error is about |grad f| / (N sqrt 12) per pixel, 16x below the
# renderer's 16 samples: at most 8e-4 on the steepest highlight of a 48x36 test image (measured
# against 4x the samples, tests/test_truth.py). At an edge it is about sqrt(strata crossed / 4) / N of
# the contrast: 3e-3 at 1024, against 2e-2 for the renderer's 64 samples and 6e-2 for its 16, so
# the truth adds < 1% to a measured RMSE. Its own seed keeps it from sharing the renderer's
# sample positions.
TRUTH_SAMPLES = 256
TRUTH_EDGE_SAMPLES = 1024
TRUTH_SEED = 0x7_2075

# --- Ray tracing robustness ------------------------------------------------------------------
# Shadow-ray origins are pushed off the surface along the geometric normal by
#     offset = SHADOW_OFFSET_RELATIVE * max(|P - c|_inf, |vertices of the hit triangle - c|_inf)
# where c is the centre of Embree's frame (accel.frame_origin): embreex starts every ray at
# tnear = 0 (shared/embreex-notes.md), so the offset is the only guard against self-intersection,
# and float32 error grows with the coordinates Embree sees. Measured (tools/stress.py, "acne vs
# SHADOW_OFFSET_RELATIVE"), on tilted planes lit 80 degrees off the normal at scales 1e-4, 1, 1e4
# and 1e5 from the origin: 2**-24 (one float32 ulp) leaves 156 of 76,800 pixels with acne,
# 2**-22 none; 2**-18 keeps a 16x margin over that while staying invisible (4e-6 of the
# scene's half-size). Scaling an epsilon with |P| is what Embree's tutorials and OSPRay do, after
# Wächter & Binder, "A Fast and Robust Method for Avoiding Self-Intersection", RTG ch. 6.
SHADOW_OFFSET_RELATIVE = 2.0 ** -18
# Floor for geometry at the origin (|P| = 0): the smallest offset that still clears float32
# subnormals by many orders of magnitude.
SHADOW_OFFSET_ABSOLUTE = 1e-30
# Shadow rays toward point and spot lights stop this fraction short of the light, so geometry
# touching the light position does not count as a blocker.
SHADOW_DISTANCE_SHRINK = 1.0 - 2.0 ** -16

# Triangles whose area is below this fraction of (longest edge)**2 are degenerate: no usable
# normal exists (a float64 cross product of edges this thin is round-off). Dropped with a warning.
DEGENERATE_AREA_RELATIVE = 1e-12

# --- Performance -----------------------------------------------------------------------------
# Rays per tile. A tile runs the whole pipeline (rays, hits, surface, shadows, shading) on one
# thread; 32k rays keep a tile's working memory at a few MB and give 10 tiles at 640x480 for 2
# threads to balance. Measured on the showcase (640x480, 1 spp), medians of 21 interleaved renders
# on a quiet machine: 16k-ray tiles 94.5 ms (1 thread) / 59.2 ms (2 threads), 32k 90.4 / 55.3;
# 64k-ray tiles were slower again on 2 threads (51.2 ms against 48.2 for 32k in another run).
TILE_RAYS = 32768
# Small images are cut into at least TILES_PER_THREAD tiles per thread (of no fewer than
# MIN_TILE_RAYS rays), so that one slow tile (the half of the image with the floor and its shadow
# rays) cannot leave a thread idle for long. A tile costs ~0.16 ms of Python (the GIL held) besides
# its rays (a 10-pixel tile 0.16 ms, 1,875 pixels 0.83 ms), so more tiles are not free. Measured on
# the 200x150, 1 spp diffuse scene of tools/bench_accuracy.py, 2 threads, medians of 15
# interleaved renders: quiet machine (load 0.5) 1/2/4/8 tiles per thread 7.75/7.83/8.46/8.29 ms;
# with another process on one core, 1 tile per thread 9.0 ms and 8 (of 1,024+ rays) 7.1 ms.
TILES_PER_THREAD = 2
MIN_TILE_RAYS = 4096
# Embree 4 C API (embree4.py), measured in docs/performance.md:
EMBREE_PACKET = 16                  # rays per packet query: 16 fastest of 4/8/16 here
EMBREE_ROBUST = True                # without it rays at exact edges/vertices leak (tests/test_embree4.py)
EMBREE_BUILD_QUALITY = "medium"     # low/high: no clear gain on the render's rays (bench_speed --engine)
# Compiled tiles (tile.py) hold only packet-sized arrays, so their size sets only how the work
# balances: at least FUSED_TILES_PER_THREAD tiles per thread on small images (not tuned: chosen).
FUSED_TILE_RAYS = 16384
FUSED_TILES_PER_THREAD = 8
# The ahead-of-time tile kernel (aot.py): a build here takes 15-30 s (2 cores, loaded); a build
# still running after 10 minutes is hung (a stuck compiler), and the render goes on with the JIT.
AOT_BUILD_TIMEOUT_S = 600
AOT_KEEP = 4                        # entries kept per machine: a few checkouts or versions side by side

# --- Output ----------------------------------------------------------------------------------
HALF_MAX = 65504.0                  # largest finite IEEE 754 half-float, the range of half EXR
DEFAULT_PNG_BIT_DEPTH = 8
DEFAULT_DISPLAY = "srgb"            # PNG display transform (image_io.DISPLAYS): plain sRGB encoding

# --- Turntables (raytrace/turntable.py) -------------------------------------------------------
# 36 frames of 10 degrees each: the usual product-turntable step, smooth enough at 12 fps.
DEFAULT_TURNTABLE_FRAMES = 36
DEFAULT_TURNTABLE_DEGREES = 360.0
# Frame rate of the GIF preview. GIF stores delays in whole centiseconds, so 12 fps is written
# as 8 cs (12.5 fps); OpenImageIO rounds the same way.
DEFAULT_TURNTABLE_FPS = 12.0
# Texture lookups (texture_kernels.py): at most this many trilinear probes along a footprint's
# longer axis (GPUs offer up to 16): on the receding checkerboard of tests/test_mesh_color_render.py
# 1 spp is 0.039 RMSE from the truth with 8, 0.076 with one probe, for at most 16 bilinear reads.
TEXTURE_MAX_ANISOTROPY = 8
# Turntable videos at constant quality: x264's CRF 18 and libvpx-vp9's CRF 24 (its 0-63 scale)
# are the encoders' "visually lossless" settings; tests/test_video.py bounds the error they leave.
VIDEO_H264_CRF = 18
VIDEO_VP9_CRF = 24
# Longest side, in pixels, of a frame in the contact sheet and the GIF: previews, not the frames
# (a 36-frame sheet of 256 px cells is 1.5k px wide; a GIF palette wastes more pixels anyway).
TURNTABLE_PREVIEW_SIZE = 256
# OpenImageIO filter that downsizes frames to previews. "triangle" does not ring (no negative
# lobes) and took 68 ms per 400x300 frame against 273 ms for resize's default lanczos3 (measured
# here, load average 9 on 2 cores); a preview does not need lanczos3's sharpness.
TURNTABLE_PREVIEW_FILTER = "triangle"
# Pixels between the cells of the contact sheet, and their colour (linear; a mid grey, 124/255
# in sRGB), so that frames stay apart whatever their background.
TURNTABLE_SHEET_GAP = 2
TURNTABLE_SHEET_GAP_COLOR = (0.2, 0.2, 0.2)

# --- Image comparison (raytrace compare, the regression suite) -------------------------------
# Differences of one channel of display values (clamped to [0, 1], sRGB-encoded; compare.py). How
# these were chosen, from tools/measure_thresholds.py's figures: docs/regression-testing.md.
COMPARE_FAIL = 0.004                # a pixel fails at one 8-bit level, 25x the half-float error
COMPARE_FAIL_PERCENT = 0.2          # an image at 0.2% of pixels: well below the smallest broad real change
COMPARE_NEIGHBOURHOOD = 1e-3        # worst 3x3 mean error (OSPRay's test): real changes to a few pixels
COMPARE_WARN = 0.001                # warn (exit 0) when a pixel moves by this, 6x the half-float error,
COMPARE_WARN_PERCENT = 0.1          # on more than 0.1% of pixels: too small to see, not noise here

# Reference images (tests/references/): small so the whole regression suite renders in seconds.
REFERENCE_WIDTH = 160               # height follows the scene's aspect ratio (4:3 -> 120)
REFERENCE_MAX_SAMPLES = 4           # the scene's samples per pixel, capped
# The real changes the suite must catch (tests/test_regression.py, tools/measure_thresholds.py).
PERTURB_LIGHT_DEGREES = 2.0
PERTURB_EXPONENT_FACTOR = 0.75      # 64 -> 48

# --- Batches (raytrace/batch.py) --------------------------------------------------------------
# Prepared scenes (meshes, normals, Embree scene) each worker process keeps, least recently used
# dropped first. Frames are submitted job by job, so a worker needs one or two at a time; 4 is
# slack for interleaving, and bounds memory (the showcase, 69k triangles, adds 16 MB of RSS per
# prepared copy, measured).
BATCH_SCENE_CACHE_SIZE = 4
# Render threads per frame on a Dask worker unless --threads says otherwise. The cluster's
# parallelism is its worker threads, one frame each (`--workers N` starts N one-thread processes,
# `dask worker` defaults to a thread per core), so a frame's own thread pool would oversubscribe.
BATCH_WORKER_RENDER_THREADS = 1
# glibc malloc thresholds restored on Dask workers started with MALLOC_TRIM_THRESHOLD_ (Dask's
# nanny sets 65536, which freezes glibc's dynamic thresholds; frames took 1.7x as long). 32 MiB
# is the ceiling glibc's dynamic mmap threshold grows to on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX),
# and glibc keeps its trim threshold at twice the mmap threshold. Measured: the teapot at
# 640x480 on one thread, 0.94-1.02 s with the nanny's setting, 0.54 s with these, 0.55 s default.
BATCH_WORKER_MMAP_THRESHOLD = 32 * 2**20
BATCH_WORKER_TRIM_THRESHOLD = 64 * 2**20
# Seconds to wait for a Dask scheduler given by --scheduler before reporting it unreachable.
BATCH_CONNECT_TIMEOUT_SECONDS = 10
