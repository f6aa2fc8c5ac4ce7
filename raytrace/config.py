"""Every number users depend on, in one place, each with a one-line reason.

Nothing else in the package hard-codes a default, a tolerance or an offset; the scene loader,
the renderer, the image writers and the tests all read them from here. The measurements behind
the numbers are in docs/configuration.md (one section per group below).
"""

# --- Scene defaults (the scene-format contract: docs/scene-format.md) ------------------------
DEFAULT_WIDTH = 640                 # VGA, the usual default of a renderer's test image
DEFAULT_HEIGHT = 480                # 4:3, like the width
DEFAULT_SAMPLES = 1                 # one ray per pixel: the textbook ray tracer
DEFAULT_BACKGROUND = (0.0, 0.0, 0.0)    # black: a miss adds no light
DEFAULT_AMBIENT = (0.0, 0.0, 0.0)   # no ambient term unless the scene asks for one
DEFAULT_FOV_DEGREES = 45.0          # vertical field of view: a moderate perspective
DEFAULT_UP = (0.0, 1.0, 0.0)        # y up
DEFAULT_LIGHT_COLOR = (1.0, 1.0, 1.0)   # white light: materials show their own colour
DEFAULT_DIFFUSE = (0.8, 0.8, 0.8)   # c_r of the default grey material
DEFAULT_EXPONENT = 32.0             # Phong/Blinn-Phong p: a medium-sized highlight
DEFAULT_SPHERE_SUBDIVISIONS = 5     # icosphere: 20 * 4**5 = 20,480 triangles
# an exact sphere (exact: true) on the embreex path (the closed form is in the Embree 4 path's
# loops): the icosphere bench_accuracy's diffuse scene uses, 81,920 triangles, denser than pixels
EXACT_SPHERE_FALLBACK_SUBDIVISIONS = 6
EXACT_SPHERES_MAX = 256             # each ray tests all; beyond, default icospheres are faster
DEFAULT_PLANE_SIZE = 10.0           # ten times the default box: a floor, not a tile
DEFAULT_BOX_SIZE = 1.0              # the unit cube
DEFAULT_SPOT_OUTER_DEGREES = 30.0   # spot cone half-angle where the light reaches 0
DEFAULT_SPOT_INNER_DEGREES = 25.0   # half-angle inside which the spot is at full strength
# Gooch cool-to-warm shading: the values of the paper's figures (Gooch, Gooch, Shirley & Cohen,
# SIGGRAPH 1998, section 4.2: k_blue = (0, 0, b), k_yellow = (y, y, 0), b = y = 0.4)
DEFAULT_GOOCH_COOL = (0.0, 0.0, 0.4)    # k_blue
DEFAULT_GOOCH_WARM = (0.4, 0.4, 0.0)    # k_yellow
DEFAULT_GOOCH_ALPHA = 0.2           # share of the object's colour in the cool end
DEFAULT_GOOCH_BETA = 0.6            # share of the object's colour in the warm end
DEFAULT_SILHOUETTE_COLOR = (0.0, 0.0, 0.0)  # black ink, as in technical illustration

# --- A camera without a position, and a mesh file as the scene (scene.py) --------------------
FRAMING_MARGIN = 1.15               # bounding sphere fills 1/1.15 of the shorter half-view
FRAMING_AZIMUTH_DEGREES = 35.0      # three-quarter view: the front and the right side both seen
FRAMING_ELEVATION_DEGREES = 25.0    # from above, so the top and the ground's shadow show
MESH_SCENE_FOV_DEGREES = 30.0       # VTK's (f3d's, ParaView's) view angle: little distortion
MESH_SCENE_BACKGROUND = (0.18, 0.18, 0.18)   # mid grey: a black or white object stays visible
MESH_SCENE_AMBIENT = (0.08, 0.08, 0.08)      # keeps the sides facing away from both lights readable
# Lights as ((right, up, back) in the camera's frame, normalised; intensity):
MESH_SCENE_KEY_LIGHT = ((-0.5, 1.0, 0.5), 0.85)  # above and to the left, casting shadows
MESH_SCENE_FILL_LIGHT = ((0.8, 0.2, 0.4), 0.3)   # from the right, a third of the key
MESH_SCENE_GROUND_DIFFUSE = (0.5, 0.5, 0.5)      # grey ground: the shadow reads, the object leads
MESH_SCENE_GROUND_SIZE = 200.0      # bounding-sphere radii: its far edge is beyond the view
MESH_SCENE_GROUND_GAP = 1e-4        # radii below the lowest point: clear of a flat base's faces

# --- Sampling (docs/configuration.md#sampling) -----------------------------------------------
SAMPLE_SEED = 0x5EED_1234           # fixed: the same image on every run and thread count
# Adaptive supersampling (sampling.py), measured by tools/tune_adaptive.py:
ADAPTIVE_CONTRAST = 16.0 / 255.0    # refine above this: fewest rays at uniform 16's FLIP
ADAPTIVE_FULL_CONTRAST = 96.0 / 255.0   # gets sqrt(N) per side: adaptive N ~ uniform N's RMSE
ADAPTIVE_EXPONENT = 0.4             # fewest rays for a squared error falling like d^2 / k^3
ADAPTIVE_MIN_SIDE = 3               # 2x2 jittered samples are worse than the centre sample alone
ADAPTIVE_GROW = 0                   # refining the neighbours too costs nearly twice the rays
ADAPTIVE_CENTRE_CORRECTION = True   # 1-sample pixels + Laplacian / 24: FLIP of uniform 16 at N=25
# The truth images of the accuracy tests and benchmark (analytic.truth_render):
TRUTH_SAMPLES = 256                 # 16x16 per pixel: 16x below the renderer's 16-sample error
TRUTH_EDGE_SAMPLES = 1024           # 32x32 at edges: adds < 1% to a measured RMSE
TRUTH_SEED = 0x7_2075               # its own: no sample positions shared with the renderer

# --- Ray tracing robustness (docs/configuration.md#ray-tracing-robustness) -------------------
SHADOW_OFFSET_RELATIVE = 2.0 ** -18     # of |P - c|_inf: 16x the smallest offset free of acne
SHADOW_OFFSET_ABSOLUTE = 1e-30      # floor at the origin: far above float32 subnormals
SHADOW_DISTANCE_SHRINK = 1.0 - 2.0 ** -16   # stop short: geometry at the light blocks nothing
DEGENERATE_AREA_RELATIVE = 1e-12    # of (longest edge)**2: below it a normal is round-off

# --- Performance (docs/configuration.md#performance) -----------------------------------------
TILE_RAYS = 32768                   # rays per tile: fastest of 16k/32k/64k on the showcase
TILES_PER_THREAD = 2                # small images: one slow tile cannot idle a thread for long
MIN_TILE_RAYS = 4096                # a tile costs ~0.16 ms of Python: not too many of them
EMBREE_PACKET = 16                  # rays per packet query: 16 fastest of 4/8/16 here
EMBREE_ROBUST = True                # without it rays at exact edges/vertices leak
EMBREE_BUILD_QUALITY = "low"        # builds in 1/3 of medium's time, the same hits and images
FUSED_TILE_RAYS = 16384             # compiled tiles hold packet-sized arrays: sets balance only
FUSED_TILES_PER_THREAD = 8          # small images: 4 was <=4% faster, left a refining pass 1 tile
FUSED_MIN_TILE_RAYS = 1024          # a compiled tile costs ~40 us of Python: >= 0.2 ms of rays
# The ahead-of-time tile kernel (pipeline/aot.py): a build takes 15-40 s here; one still
# running after 10 minutes is hung (a stuck compiler), and the render goes on with the JIT.
AOT_BUILD_TIMEOUT_S = 600
AOT_KEEP = 4                        # entries kept per machine: checkouts or versions side by side
# glibc's malloc in a command (cli/main.py): freed memory kept for the next arrays, not handed back
# to the kernel and faulted in again page by page (docs/configuration.md#performance)
MALLOC_TRIM_THRESHOLD = 256 << 20   # bytes free at the heap's top before it is given back
MALLOC_MMAP_THRESHOLD = 32 << 20    # arrays from this size mapped on their own (glibc's maximum)
CODE_CACHE_MAX_TEXTS = 2048         # compiled dataclass methods kept: 16x a render's
# The set-up cache (io/cache.py): least recently used entries removed beyond this; a scene's
# packed entry is ~10 MB, so 2 GiB holds ~200 scenes (RAYTRACE_CACHE_LIMIT overrides it)
CACHE_LIMIT_BYTES = 2 << 30
CACHE_PRUNE_TO = 0.75               # prune down to this share of the limit: not on every write
CACHE_PRUNE_EVERY_S = 600.0         # a scan stats every entry (~10 us each): once per burst
CACHE_TOUCH_S = 3600.0              # a hit marks its entry used at most hourly, not on every hit

# --- Output ----------------------------------------------------------------------------------
HALF_MAX = 65504.0                  # largest finite IEEE 754 half-float, the range of half EXR
DEFAULT_PNG_BIT_DEPTH = 8           # what every viewer reads
DEFAULT_DISPLAY = "srgb"            # PNG display transform (image_io.DISPLAYS): plain sRGB
PNG_ZLIB_LEVEL = 4                  # io/png.py: OpenImageIO's file size (+1%) in 1/4 its time

# --- Turntables and textures (docs/configuration.md#turntables-and-textures) -----------------
DEFAULT_TURNTABLE_FRAMES = 36       # 10 degrees a frame: the usual product-turntable step
DEFAULT_TURNTABLE_DEGREES = 360.0   # a full turn
DEFAULT_TURNTABLE_FPS = 12.0        # smooth enough at 10 degrees; GIF writes it as 8 cs
TEXTURE_MAX_ANISOTROPY = 8          # trilinear probes along a footprint: half the error of one
VIDEO_H264_CRF = 18                 # x264's "visually lossless" constant quality
VIDEO_VP9_CRF = 24                  # libvpx-vp9's "visually lossless" (its 0-63 scale)
TURNTABLE_PREVIEW_SIZE = 256        # longest side of a sheet cell or GIF frame: a preview
TURNTABLE_PREVIEW_FILTER = "triangle"   # does not ring, 4x faster than lanczos3
TURNTABLE_SHEET_GAP = 2             # pixels between the contact sheet's cells
TURNTABLE_SHEET_GAP_COLOR = (0.2, 0.2, 0.2)  # linear mid grey (124/255 sRGB): frames stay apart

# --- Image comparison (raytrace compare, the regression suite) -------------------------------
# One channel of display values (clamped to [0, 1], sRGB-encoded; compare.py); how these were
# chosen, from tools/measure_thresholds.py's figures: docs/regression-testing.md.
COMPARE_FAIL = 0.004                # a pixel fails at one 8-bit level, 25x the half-float error
COMPARE_FAIL_PERCENT = 0.2          # an image at 0.2% of pixels: below the smallest broad change
COMPARE_NEIGHBOURHOOD = 1e-3        # worst 3x3 mean error (OSPRay's): changes to a few pixels
COMPARE_WARN = 0.001                # warn (exit 0) at this, 6x the half-float error,
COMPARE_WARN_PERCENT = 0.1          # on more than 0.1% of pixels: too small to see, not noise
# FLIP's observer: a 0.7 m wide 4K screen seen from 0.7 m, 67.02 pixels per degree (its default)
FLIP_PPD = 0.7 * (3840 / 0.7) * 3.141592653589793 / 180
REFERENCE_WIDTH = 160               # references small: the suite renders them in seconds
REFERENCE_MAX_SAMPLES = 4           # the scene's samples per pixel, capped, for the same reason
PERTURB_LIGHT_DEGREES = 2.0         # a real change the suite must catch: the key light turned
PERTURB_EXPONENT_FACTOR = 0.75      # another: every highlight exponent, 64 -> 48

# --- Batches (raytrace/batch.py; docs/configuration.md#batches) ------------------------------
BATCH_SCENE_CACHE_SIZE = 4          # prepared scenes a worker keeps: it needs 1-2, 16 MB each
BATCH_WORKER_RENDER_THREADS = 1     # the cluster's parallelism is its worker threads
BATCH_WORKER_MMAP_THRESHOLD = 32 * 2**20    # glibc's own ceiling: the nanny's 64k slows frames
BATCH_WORKER_TRIM_THRESHOLD = 64 * 2**20    # twice the mmap threshold, as glibc keeps it
BATCH_CONNECT_TIMEOUT_SECONDS = 10  # then a --scheduler that does not answer is reported
