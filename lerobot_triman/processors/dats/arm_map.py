"""Which recorded per-frame features belong to which arm, so an arm's streams can move together.

Default, for this plugin's robot naming: names and camera keys starting `left_` -> L, `right_` -> R, `aux_` -> O
(`left_joint_1.pos`, `observation.images.aux_wrist`). A vector feature (`observation.state`, `action`) is split
per entry by its `names`; a camera or an unnamed feature by the last dotted part of its key. Explicit
`features` entries (feature key -> arm) take precedence over prefixes.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field

# Dataset bookkeeping columns: recomputed for any rebuilt episode, never retimed.
BOOKKEEPING = frozenset({"timestamp", "frame_index", "episode_index", "index", "task_index"})
CAMERA_DTYPES = frozenset({"video", "image"})
LANGUAGE_DTYPE = "language"  # LeRobot's language_persistent / language_events columns


@dataclass(frozen=True)
class ArmMap:
    prefixes: Mapping[str, tuple[str, ...]]  # arm id -> name prefixes
    features: Mapping[str, str] = field(default_factory=dict)  # feature key -> arm id

    @property
    def arms(self) -> tuple[str, ...]:
        return tuple(self.prefixes)

    def arm_of_name(self, name: str) -> str | None:
        """The arm whose prefix starts `name` (the longest prefix wins), or None."""
        matches = [(len(p), arm) for arm, prefixes in self.prefixes.items() for p in prefixes if name.startswith(p)]
        return max(matches)[1] if matches else None

    @classmethod
    def from_json(cls, obj: object) -> "ArmMap":
        """From `{"arms": {"L": ["left_"], ...}, "features": {"observation.images.top": "O"}}`; ValueError if
        malformed."""
        if not isinstance(obj, dict) or set(obj) - {"arms", "features"} or not isinstance(obj.get("arms"), dict):
            raise ValueError('an arm map is {"arms": {ARM: [PREFIX, ...]}, "features": {FEATURE_KEY: ARM}}')
        prefixes = {}
        for arm, values in obj["arms"].items():
            values = [values] if isinstance(values, str) else values
            if not arm or not isinstance(values, list) or not all(isinstance(v, str) and v for v in values):
                raise ValueError(f"arm '{arm}': prefixes must be a list of non-empty strings")
            prefixes[arm] = tuple(values)
        if not prefixes:
            raise ValueError("an arm map needs at least one arm")
        features = obj.get("features", {})
        if not isinstance(features, dict) or any(v not in prefixes for v in features.values()):
            raise ValueError(f"'features' must map feature keys to arms of {list(prefixes)}")
        return cls(prefixes, dict(features))

    @classmethod
    def from_spec(cls, spec: str) -> "ArmMap":
        """From the CLI form `L=left_,R=right_,O=aux_` (an arm may appear more than once)."""
        prefixes: dict[str, list[str]] = {}
        for item in filter(None, (part.strip() for part in spec.split(","))):
            arm, sep, prefix = item.partition("=")
            if not sep or not arm or not prefix:
                raise ValueError(f"'{item}' is not ARM=PREFIX (e.g. L=left_,R=right_)")
            prefixes.setdefault(arm, []).append(prefix)
        return cls.from_json({"arms": prefixes})


DEFAULT_ARM_MAP = ArmMap({"L": ("left_",), "R": ("right_",), "O": ("aux_",)})


@dataclass(frozen=True)
class FeatureArms:
    """The arm map applied to a dataset's features."""

    vectors: dict[str, list[str | None]]  # vector feature key -> arm of each entry
    cameras: dict[str, str | None]  # camera key -> arm
    unmapped: list[str]  # features or entries that belong to no arm, e.g. "observation.state[speed]"


def assign_arms(features: Mapping[str, Mapping], arm_map: ArmMap) -> FeatureArms:
    """Assign every non-bookkeeping per-frame feature (LeRobot `info.json` feature specs) to an arm."""
    vectors: dict[str, list[str | None]] = {}
    cameras: dict[str, str | None] = {}
    unmapped: list[str] = []
    for key, spec in features.items():
        if key in BOOKKEEPING or spec.get("dtype") == LANGUAGE_DTYPE:  # language rows: retimed by `language`
            continue
        whole = arm_map.features.get(key) or arm_map.arm_of_name(key.rsplit(".", 1)[-1])
        if spec.get("dtype") in CAMERA_DTYPES:
            cameras[key] = whole
            if whole is None:
                unmapped.append(key)
            continue
        names = entry_names(spec)
        if names is None or key in arm_map.features:
            size = _size(spec)
            vectors[key] = [whole] * size
            if whole is None:
                unmapped.append(key)
            continue
        vectors[key] = [arm_map.arm_of_name(n) for n in names]
        unmapped += [f"{key}[{n}]" for n, arm in zip(names, vectors[key], strict=True) if arm is None]
    return FeatureArms(vectors, cameras, unmapped)


def entry_names(spec: Mapping) -> list[str] | None:
    """A feature's per-entry names: a list, or a dict holding one list (older datasets' {"motors": [...]})."""
    names = spec.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if isinstance(names, list) and len(names) == _size(spec) and all(isinstance(n, str) for n in names):
        return names
    return None


def _size(spec: Mapping) -> int:
    size = 1
    for dim in spec.get("shape") or (1,):
        size *= dim
    return size
