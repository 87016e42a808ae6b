"""Configuration of the synthetic world: difficulty knobs, cameras, split presets.

Every knob is a plain field of the frozen ``WorldConfig`` (hashable, so it can be a
static argument of ``jax.jit``). ``validate`` raises ``ValueError`` naming the field.

Difficulty knobs (what each makes harder):

* ``trail_contrast``: colour difference between trail and surroundings (1 = natural
  dirt-on-grass, 0 = invisible trail). Lower hurts both views.
* ``shadow_density``: fraction of the ground under dappled canopy shadow, on top of the
  trees' own shadows. Shadows draw dark bands across the trail that look like edges;
  they hurt the low ground view most, which sees them large and close. 0.2 (was 0.45):
  the dapple is one pattern on the ground that both cameras see, so it made the two
  robots fail on the same scenes (strong-sun scenes had the most both-wrong pairs).
* ``tree_density``: trees per square metre of forest (it used to be trees per metre of
  trail, in a corridor along it). Trunks occlude the ground view; canopies shadow the
  ground. The forest is uniform over a box aligned with the trail's chord that reaches
  ``forest_margin_m`` beyond every trail and branch vertex; only the trail and the branch
  (plus a trunk's clearance) are kept free. Uniform on purpose: with trees only near the
  trail, a ground camera turned away from it (limited view) saw trees on the trail's side
  and open land on the other, and a linear probe on 8x8 thumbnails told ML from MR 57-60%
  of the time (``jaxtrail.world.probe``; chance 50%); with the uniform forest, 48-52%.
  0.08 / m^2 matches the old corridor's density within about 4 m of the trail edge. A
  scene gets ``round(tree_density * box area)`` trees, at most ``max_trees`` (768 covers
  the largest box of 2,000 sampled scenes at the defaults: 660 trees).
* ``forest_margin_m``: how far the forest box reaches beyond the trail. The renderer
  draws only the ``trees_per_camera`` trees nearest a point 8 m in front of the camera;
  for a limited-view pose that point lies at most about 9 m from the trail, and the 20
  nearest trees at 0.08 / m^2 lie within about 9-13 m of it, so 25 m keeps the box edge
  out of every view (``tests/test_world_probe.py`` checks it).
* ``canopy_base_range``, ``canopy_radius_range``: canopies that hang at the aerial
  camera's altitude hide the trail ahead from it (the ground camera looks under them).
* ``trail_width_range``: metres, narrow path to forest road, log-uniform. (1.2, 3.0) (was
  0.6 to 3.0): at the quick profile's 48x48 a 0.6 m path ten metres ahead is three pixels
  wide in both views, and narrow paths were the main shared cause of both-wrong pairs.
* ``branch_probability``: chance that a side branch splits off the trail; the label always
  follows the main trail, so a branch is a distractor for both views.
* ``brightness_range``, ``fog_range``: lighting (time of day and weather, sampled per
  scene, so shared by both cameras).
* ``sensor_noise``: standard deviation of per-pixel Gaussian noise on [0, 1] images.
* ``lookahead_m``: how far along the centreline the hiker's target lies; ``alpha`` points
  there. The aerial view sees well past it, so bends beyond it mislead the aerial view.

View-specific nuisances. The papers' two robots fail on different pairs (77.5% and 78.4%
alone, 95.2% fused: independent errors would leave 22.5% x 21.6% = 4.9% of pairs both
wrong, and a 95.2% head needs at most 4.8%). Scene-level difficulty is seen by both cameras
and makes their errors coincide, so the difficulty here comes mostly from what each camera alone sees, per pair:

* ``exposure_sigma``: each camera's own auto-exposure, a log-normal gain
  ``exp(exposure_sigma * N(0, 1))`` drawn per camera and pair (two cameras, two exposure
  loops); 0.45 gives gains of 0.4-2.5 at two sigma: dark or washed-out frames of one robot.
* ``bush_probability``, ``bush_radius_range``, ``bush_distance_range``,
  ``bush_lateral_m``: a bush (a sphere of foliage resting on the ground, ``radius``
  metres) with its near side ``distance`` metres in front of the ground robot, up to
  ``bush_lateral_m`` to either side. The low ground camera sees it filling most of its
  image; the aerial camera sees it small, near the robot at the bottom of its image.
  0.3, (0.6, 1.0) m, (0.2, 0.8) m, 1 m.
* ``leaf_probability``, ``leaf_radius_range``, ``leaf_distance_range``,
  ``leaf_lateral_m``: foliage by the drone's lens (a branch tip of a tree it flies
  beside): a sphere on the aerial camera's optical axis whose near side is ``distance``
  metres away; it hides much of the aerial image and lies far above the ground camera's
  field of view. 0.25, (0.35, 0.6) m, (0.05, 0.35) m, 0.6 m.

The occluders are real objects of the scene, rendered in both views (``render.
pair_occluders``), never a label-dependent edit of an image; they cast no shadows.

Poses: ``yaw_offsets_deg`` (-30, 0, 30) with ``yaw_jitter_deg`` 6, as the papers point
the robot 30 deg left, straight and 30 deg right. ``yaw_continuum_fraction`` (0; was 0.4)
of poses take a yaw uniform in +-``yaw_continuum_deg`` instead: the continuum put many
poses right at the +-15 deg class boundary, where both cameras see the same ambiguous
alpha, and those pairs were 70% of the both-wrong ones. ``label_margin_deg`` (6): a split
never takes a pose whose alpha lies within that many degrees of +-``beta_deg`` (trail bends
still move alpha off the three headings; that the papers' data had few samples at the
boundaries is our assumption from their three headings). The label is still exact:
alpha from the geometry.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from jaxtrail.checks import as_image_size


#: The readings of a limited-view pair's aerial pose (module docstring, limited view).
LIMITED_VIEW_AERIAL = ("basic", "turned")


@dataclass(frozen=True)
class WorldConfig:
    """The synthetic world's knobs. All angles in degrees, distances in metres."""

    image_size: tuple[int, int] = (48, 48)
    """(H, W) of both cameras' images, pixels."""
    trail_contrast: float = 0.85
    """Colour difference between trail and surroundings (1: natural dirt on grass; 0: an invisible trail)."""
    shadow_density: float = 0.2
    """Fraction of the ground under dappled canopy shadow, on top of the trees' own shadows."""
    tree_density: float = 0.08
    """Trees per square metre of forest (a uniform box around the trail; trail and branch kept free)."""
    trail_width_range: tuple[float, float] = (1.2, 3.0)
    """Trail width, metres, log-uniform: narrow path to forest road."""
    branch_probability: float = 0.3
    """Chance that a side branch (a distractor: the label follows the main trail) splits off the trail."""
    brightness_range: tuple[float, float] = (0.55, 1.15)
    """Scene lighting (time of day), sampled per scene and shared by both cameras."""
    fog_range: tuple[float, float] = (0.0, 0.04)
    """Scene fog density (weather), sampled per scene and shared by both cameras."""
    sensor_noise: float = 0.04
    """Standard deviation of per-pixel Gaussian noise on [0, 1] images."""
    lookahead_m: float = 5.0
    """How far along the centreline the hiker's target lies, metres; alpha points there."""
    exposure_sigma: float = 0.45
    """Each camera's own auto-exposure: a log-normal gain exp(sigma * N(0, 1)) per camera and pair."""
    bush_probability: float = 0.3
    """Chance of a bush in front of the ground robot (fills the ground view, small from the air)."""
    bush_radius_range: tuple[float, float] = (0.6, 1.0)
    """Radius of the bush's sphere of foliage, metres."""
    bush_distance_range: tuple[float, float] = (0.2, 0.8)
    """Distance of the bush's near side in front of the ground robot, metres."""
    bush_lateral_m: float = 1.0
    """Largest sideways offset of the bush from the ground robot's axis, metres."""
    leaf_probability: float = 0.25
    """Chance of foliage by the drone's lens (hides much of the aerial view, unseen from the ground)."""
    leaf_radius_range: tuple[float, float] = (0.35, 0.6)
    """Radius of the foliage sphere by the drone's lens, metres."""
    leaf_distance_range: tuple[float, float] = (0.05, 0.35)
    """Distance of the foliage's near side along the aerial camera's optical axis, metres."""
    leaf_lateral_m: float = 0.6
    """Largest sideways offset of the foliage from the aerial camera's axis, metres."""
    canopy_base_range: tuple[float, float] = (2.6, 5.5)
    """Height of a tree's canopy base, metres (canopies at the drone's altitude hide the trail from it)."""
    canopy_radius_range: tuple[float, float] = (1.4, 3.2)
    """Radius of a tree's canopy, metres."""
    beta_deg: float = 15.0
    """Class boundary beta: alpha beyond +-beta degrees is move-left / move-right, within it go-straight."""
    ground_height: float = 1.7
    """Ground camera height, metres (SF-Cooper section 5.1: 1.7 m)."""
    ground_pitch_deg: float = 10.0
    """Ground camera pitch below the horizon, degrees."""
    ground_hfov_deg: float = 52.0
    """Ground camera horizontal field of view, degrees."""
    aerial_height_range: tuple[float, float] = (3.2, 4.7)
    """Aerial camera height, metres (SF-Cooper section 5.1: 3.2-4.7 m)."""
    aerial_back_range: tuple[float, float] = (0.0, 1.0)
    """How far the aerial camera hovers behind the ground robot, metres."""
    aerial_hfov_deg: float = 90.0
    """Aerial camera horizontal field of view, degrees."""
    aerial_robot_row: float = 0.96
    """Row (fraction of the image height from the top) where the ground robot appears in the aerial image."""
    yaw_offsets_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    """Pose headings relative to the trail, degrees (the papers: 30 deg left, straight, 30 deg right)."""
    yaw_jitter_deg: float = 6.0
    """Random jitter added to each pose heading, degrees."""
    yaw_continuum_fraction: float = 0.0
    """Fraction of poses whose yaw is uniform in +-yaw_continuum_deg instead of the three headings."""
    yaw_continuum_deg: float = 45.0
    """Half-width of the yaw continuum, degrees."""
    lateral_offset_fraction: float = 0.6
    """Largest sideways offset of a pose from the trail centre, a fraction of half the trail width."""
    label_margin_deg: float = 6.0
    """Split poses never have alpha within this many degrees of a class boundary (+-beta)."""
    limited_view_yaw_deg: tuple[float, float] = (60.0, 82.0)
    """Limited view: the ground robot turned this far from the trail direction, degrees."""
    limited_view_max_trail_pixels: int = 2
    """Limited view: a pose is redrawn until its ground image shows at most this many trail pixels."""
    limited_view_aerial: Literal["basic", "turned"] = "basic"
    """The aerial robot of a limited-view pair: basic keeps a basic ML/MR pose, turned turns with the ground robot."""
    trail_segments: int = 64
    """Segments of the trail's centreline (a static size)."""
    branch_segments: int = 16
    """Segments of the side branch (a static size)."""
    max_trees: int = 768
    """Trees a scene holds at most (a static size)."""
    forest_margin_m: float = 25.0
    """How far the forest box reaches beyond every trail and branch vertex, metres."""
    trees_per_camera: int = 20
    """Trees the renderer draws per camera: those nearest a point 8 m in front of it."""

    def __post_init__(self):
        # Values a user would reasonably pass: an int image size (a square), lists for tuples.
        object.__setattr__(self, "image_size", as_image_size(self.image_size, "WorldConfig.image_size"))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))


def validate(config: WorldConfig) -> WorldConfig:
    """Checks every field; raises ``ValueError`` naming the first bad one."""

    def bad(name, why):
        raise ValueError(f"WorldConfig.{name}: {why} (got {getattr(config, name)!r})")

    h, w = config.image_size
    if int(h) != h or int(w) != w or h < 1 or w < 1:
        bad("image_size", "height and width must be positive integers")
    lo, hi = config.trail_width_range
    if not 0 < lo <= hi:
        bad("trail_width_range", "widths must be positive with min <= max")
    for name in ("trail_contrast", "shadow_density", "branch_probability", "yaw_continuum_fraction"):
        if not 0.0 <= getattr(config, name) <= (1.0 if name != "trail_contrast" else 10.0):
            bad(name, "out of range")
    for name in ("bush_probability", "leaf_probability"):
        if not 0.0 <= getattr(config, name) <= 1.0:
            bad(name, "must be in [0, 1]")
    for name in ("tree_density", "sensor_noise", "yaw_jitter_deg", "lateral_offset_fraction",
                 "exposure_sigma", "bush_lateral_m", "leaf_lateral_m", "label_margin_deg"):
        if getattr(config, name) < 0:
            bad(name, "must be >= 0")
    for name in ("brightness_range", "fog_range", "aerial_height_range", "aerial_back_range",
                 "limited_view_yaw_deg", "canopy_base_range", "canopy_radius_range",
                 "bush_radius_range", "bush_distance_range", "leaf_radius_range", "leaf_distance_range"):
        lo, hi = getattr(config, name)
        if not 0 <= lo <= hi:
            bad(name, "must be a non-negative (min, max) with min <= max")
    if not 0 < config.lookahead_m < config.trail_segments / 2:
        bad("lookahead_m", f"must be in (0, {config.trail_segments / 2})")
    if not 0 <= config.beta_deg < 90:
        bad("beta_deg", "must be in [0, 90)")
    if config.aerial_height_range[0] <= 0 or config.ground_height <= 0:
        bad("ground_height" if config.ground_height <= 0 else "aerial_height_range",
            "camera heights must be positive")
    for name in ("ground_hfov_deg", "aerial_hfov_deg"):
        if not 1 <= getattr(config, name) < 170:
            bad(name, "must be in [1, 170)")
    if not 0.5 <= config.aerial_robot_row < 1:
        bad("aerial_robot_row", "must be in [0.5, 1)")
    if config.limited_view_yaw_deg[0] <= config.ground_hfov_deg / 2:
        bad("limited_view_yaw_deg", "must start outside the ground camera's half field of view")
    if config.trail_segments < 48 or config.branch_segments < 2:
        bad("trail_segments", "need at least 48 trail and 2 branch segments")
    if int(config.limited_view_max_trail_pixels) != config.limited_view_max_trail_pixels \
            or config.limited_view_max_trail_pixels < 0:
        bad("limited_view_max_trail_pixels", "must be an integer >= 0")
    if config.limited_view_aerial not in LIMITED_VIEW_AERIAL:
        bad("limited_view_aerial", f"must be one of {list(LIMITED_VIEW_AERIAL)}")
    if config.forest_margin_m < 0:
        bad("forest_margin_m", "must be >= 0")
    if not 1 <= config.trees_per_camera <= config.max_trees:
        bad("trees_per_camera", "must be in [1, max_trees]")
    if not config.yaw_offsets_deg:
        bad("yaw_offsets_deg", "needs at least one offset")
    return config


@dataclass(frozen=True)
class SplitSpec:
    """One split: basic locations and limited-view locations, disjoint from other splits."""

    basic_locations: int
    basic_pairs_per_location: int
    limited_locations: int = 0
    limited_pairs_per_location: int = 80

    @property
    def size(self) -> int:
        return (self.basic_locations * self.basic_pairs_per_location
                + self.limited_locations * self.limited_pairs_per_location)


@dataclass(frozen=True)
class Preset:
    """A world and its splits. Split order fixes the location ids (unique across splits)."""

    name: str
    world: WorldConfig
    splits: dict = field(default_factory=dict)  # split name -> SplitSpec, ordered

    def __hash__(self):  # dict field: hash by name and world
        return hash((self.name, self.world, tuple(self.splits.items())))

    def location_offset(self, split: str) -> int:
        """First location id of ``split``; ids run basic locations then limited ones."""
        offset = 0
        for name, spec in self.splits.items():
            if name == split:
                return offset
            offset += spec.basic_locations + spec.limited_locations
        raise ValueError(f"preset {self.name!r} has no split {split!r}; it has {list(self.splits)}")


SPLITS = ("train", "fusion", "test")

PRESETS: dict[str, Preset] = {
    # SF-Cooper's sizes: train 15,120 pairs (12,320 basic + 35 limited-view locations x 80),
    # test 4,808 (3,608 basic + 15 x 80). The fusion split is held out from the classifiers
    # for the fusion heads, about 6:4 against the test split as DL-Cooper's fusion ratio.
    "paper": Preset(
        name="paper",
        world=WorldConfig(image_size=(224, 224)),
        splits={
            "train": SplitSpec(280, 44, 35, 80),
            "fusion": SplitSpec(123, 44, 22, 80),
            "test": SplitSpec(82, 44, 15, 80),
        },
    ),
    # The paper world (224 x 224) on a few locations, for the paper-smoke profile
    # (jaxtrail.configs.paper_smoke): every split holds all three classes (basic locations
    # are class-balanced) and the test split two limited-view locations, few enough pairs
    # that AlexNet runs on 2 CPU cores in minutes. The renderer draws 64 pairs a call (a
    # chunk of up to 8 locations is padded to a multiple of 64, and so is every redraw of
    # limited-view poses): 64 pairs a split, and few limited-view pairs to redraw.
    "paper-smoke": Preset(
        name="paper-smoke",
        world=WorldConfig(image_size=(224, 224)),
        splits={
            "train": SplitSpec(8, 8),
            "fusion": SplitSpec(8, 8),
            "test": SplitSpec(7, 8, 2, 4),
        },
    ),
    # Small enough to render in seconds and to train on 2 CPU cores in minutes.
    "quick": Preset(
        name="quick",
        world=WorldConfig(image_size=(48, 48)),
        splits={
            "train": SplitSpec(80, 30, 12, 40),
            "fusion": SplitSpec(30, 30, 6, 40),
            "test": SplitSpec(30, 30, 8, 40),
        },
    ),
}


def get_preset(preset: str | Preset, **world_overrides) -> Preset:
    """Looks up a preset by name (or passes one through), optionally overriding knobs."""
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
        preset = PRESETS[preset]
    if world_overrides:
        preset = dataclasses.replace(preset, world=dataclasses.replace(preset.world, **world_overrides))
    validate(preset.world)
    for name, spec in preset.splits.items():
        if spec.size <= 0:
            raise ValueError(f"preset {preset.name!r}: split {name!r} is empty")
        if min(spec.basic_locations, spec.limited_locations, spec.basic_pairs_per_location,
               spec.limited_pairs_per_location) < 0:
            raise ValueError(f"preset {preset.name!r}: split {name!r} has a negative count")
    return preset
