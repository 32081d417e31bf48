"""A bake's settings, and what a bake returns."""

from dataclasses import dataclass, field

FEET = ("foot_ik", "foot_align", "foot_lock")  # the feet stage's switches: the legs are read if any is on


@dataclass
class Settings:
    frame_start: int | None = None  # default: the scene's start
    frame_end: int | None = None  # default: where the walker reaches the end of the path
    speed: float | None = None  # m/s; default: stride-matched
    forward_axis: str = "-Y"  # the armature's local axis its character faces
    contacts: dict | None = None  # {role: "BONE:head|tail|sole|X/Y/Z"}; default: found from bone names
    action_name: str | None = None  # default: "<armature>_walk"
    replace: bool = False
    paper: bool = False  # the paper's method only: switches off everything below
    foot_ik: bool = True  # plant the feet by two-bone leg IK
    foot_align: bool = True  # pitch and roll planted feet to the surface
    foot_lock: bool = True  # keep planted feet fixed in the world for their stance
    swing_clearance: float = 0.05  # m a swinging foot's sole is kept over the terrain (with the IK); 0: off
    smoothing: bool = True  # slopes from the footprint, not one point
    smoothing_window: float | None = None  # metres along the path; default: the flat walk's stride
    allow_ground_error: float | None = None  # mm of ground error accepted on purpose; None: the checks' own
    simplify: float | None = None  # fewer keys, each curve within this of the dense bake; None: every frame
    holes: str = "error"  # no ground under the path: "error", or "hold" the last ground over it
    verify: str = "risky"  # the frames Blender plays to check the bake: "risky" ones and a spread, or "all"
    root_motion: str = "object"  # what carries the travel: the armature "object", or its top-level "bone"

    def uses(self, feature):
        """Whether a feature beyond the paper is on: its own switch, unless paper mode is."""
        return not self.paper and getattr(self, feature)

    def plants(self):
        """Whether the feet stage plants the feet (so the bake needs the legs): any of its switches on."""
        return any(self.uses(f) for f in FEET)


@dataclass
class Result:
    action: object
    report: dict
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)  # what the user should know and nothing is wrong with: walks left out
    ground_notes: list = field(default_factory=list)  # and walks made on other ground than their slot's
