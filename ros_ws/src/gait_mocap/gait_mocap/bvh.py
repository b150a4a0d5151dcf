"""BVH (Biovision Hierarchy) reader: hierarchy, motion, vectorised forward kinematics.

Written with numpy rather than a library: the one BVH package on PyPI (``bvh`` 0.3, a small
pure-Python token tree) has no forward kinematics and walks frames in Python, which is far too
slow for 10 000-frame files; a parser plus a vectorised FK is about 300 lines.

Format handled: any number of ``ROOT`` hierarchies, ``JOINT`` and ``End Site`` nodes, any
``CHANNELS`` order and rotation order (``Xrotation``/``Yrotation``/``Zrotation`` in any
sequence, intrinsic, i.e. the local rotation is the product of the elementary rotations in
the listed order), position channels on any joint (added to the ``OFFSET``), CRLF or LF line
ends, tabs and extra whitespace. Broken files (truncated motion, a frame with the wrong number
of values, non-numeric or non-finite values, unbalanced braces, a bad ``Frames``/``Frame
Time`` header, binary data) raise ``MocapFormatError`` naming the problem.

Joint names: CMU/Daz (``hip``, ``rThigh``, ``rShin``, ``rFoot``, ``neck``), MotionBuilder
(``Hips``, ``RightUpLeg``, ``RightLeg``, ``RightFoot``, ``Neck``) and common variants
(``RightHip``/``RightKnee``/``RightAnkle``, ``thigh_r``, ...) map to the canonical joints of
``gait_mocap.trial``; the toe is the distal End Site below the ankle; the heel, which BVH
skeletons do not have, is estimated as a point on the foot (see ``bvh_to_trial``).

Forward kinematics, for every joint ``j`` with parent ``p`` and every frame:
``R_j = R_p @ R_local_j`` and ``x_j = x_p + R_p @ (offset_j + translation_j)``; an End Site is a
point ``x_p + R_p @ offset``. Units are those of the file (``OFFSET`` and position channels).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gait_contract.errors import GaitInputError, JointNameError, MocapFormatError
from gait_mocap.trial import (
    SEED_HIP_TO_ANKLE_FRACTION,
    MocapTrial,
    detect_start_frames,
    detect_unit,
    unit_scale,
)

__all__ = [
    'Bvh', 'BvhJoint', 'bvh_to_trial', 'find_leg_joints', 'load_bvh', 'parse_bvh', 'read_bvh',
]

_ROTATION_AXES = {'xrotation': 0, 'yrotation': 1, 'zrotation': 2}
_POSITION_AXES = {'xposition': 0, 'yposition': 1, 'zposition': 2}
_HEADER_RE = re.compile(
    r'\s*Frames\s*:[ \t]*(\S+)[ \t]*\r?\n\s*Frame\s+Time\s*:[ \t]*(\S+)[ \t]*(?:\r?\n|$)',
    re.IGNORECASE)
_MOTION_RE = re.compile(r'^[ \t]*MOTION[ \t]*\r?$', re.MULTILINE)


@dataclass(frozen=True)
class BvhJoint:
    """One node of the hierarchy.

    Attributes:
        name: joint name; an End Site is named ``'<parent name>/End Site'``.
        parent: index of the parent node in ``Bvh.joints``, -1 for a root.
        offset: rest offset from the parent, shape (3,), file units, parent frame.
        channels: channel names as written (e.g. ``('Zrotation', 'Xrotation', 'Yrotation')``).
        channel_start: column of the first channel in ``Bvh.motion``.
        end_site: True for an End Site (no channels).
    """

    name: str
    parent: int
    offset: NDArray[np.float64]
    channels: tuple[str, ...]
    channel_start: int
    end_site: bool = False


@dataclass(frozen=True)
class Bvh:
    """A parsed BVH file.

    Attributes:
        joints: every node, parents before children (file order), End Sites included.
        frame_time_s: the ``Frame Time`` (s).
        motion: channel values, shape (n_frames, n_channels); rotations in degrees, positions
            in file units.
        source: where it came from (path or ``'<string>'``), for messages.
    """

    joints: tuple[BvhJoint, ...]
    frame_time_s: float
    motion: NDArray[np.float64]
    source: str = '<string>'

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.motion.shape[0])

    @property
    def names(self) -> tuple[str, ...]:
        """Node names in ``joints`` order."""
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        """Position of the node called ``name`` (``KeyError`` if absent)."""
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise KeyError(name)

    def children(self, index: int) -> list[int]:
        """Indices of the direct children of node ``index``."""
        return [i for i, j in enumerate(self.joints) if j.parent == index]

    def ancestors(self, index: int) -> list[int]:
        """Node ``index`` and all its ancestors, root first."""
        chain = []
        while index >= 0:
            chain.append(index)
            index = self.joints[index].parent
        return chain[::-1]

    def forward_kinematics(
        self,
        nodes: list[int] | None = None,
        *,
        frames: NDArray[np.intp] | slice | None = None,
        rest: bool = False,
    ) -> dict[int, NDArray[np.float64]]:
        """Global positions of nodes over frames, vectorised over frames.

        Args:
            nodes: node indices wanted (their ancestors are computed as needed); None = all.
            frames: frame selection (index array or slice); None = all frames.
            rest: if True, the rest pose (every channel zero), one frame.

        Returns:
            Node index -> positions, shape (n_selected_frames, 3), file units and axes.
        """
        if rest:
            motion = np.zeros((1, self.motion.shape[1]))
        else:
            motion = self.motion if frames is None else self.motion[frames]
        n = motion.shape[0]
        wanted = range(len(self.joints)) if nodes is None else nodes
        needed = sorted({a for i in wanted for a in self.ancestors(i)})
        rot: dict[int, NDArray[np.float64]] = {}
        pos: dict[int, NDArray[np.float64]] = {}
        for i in needed:
            joint = self.joints[i]
            local_t = np.broadcast_to(joint.offset, (n, 3)).copy()
            local_r: NDArray[np.float64] | None = None
            for k, channel in enumerate(joint.channels):
                key = channel.lower()
                values = motion[:, joint.channel_start + k]
                if key in _POSITION_AXES:
                    local_t[:, _POSITION_AXES[key]] += values
                else:
                    elem = _elementary(_ROTATION_AXES[key], np.radians(values))
                    local_r = elem if local_r is None else local_r @ elem
            if joint.parent < 0:
                pos[i] = local_t
                rot[i] = local_r if local_r is not None else _identity(n)
            else:
                parent_r = rot[joint.parent]
                pos[i] = pos[joint.parent] + np.einsum('nij,nj->ni', parent_r, local_t)
                rot[i] = parent_r if local_r is None else parent_r @ local_r
        return {i: pos[i] for i in wanted}


def _identity(n: int) -> NDArray[np.float64]:
    return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()


def _elementary(axis: int, angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices about one axis, shape (n, 3, 3), angle in rad (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((angle.size, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def load_bvh(path: str | Path) -> Bvh:
    """Read and parse a BVH file.

    Raises:
        MocapFormatError: missing, empty, binary or malformed file.
    """
    path = Path(path)
    if not path.exists():
        raise MocapFormatError(path, 'file not found')
    if not path.is_file():
        raise MocapFormatError(path, 'not a regular file')
    data = path.read_bytes()
    if not data.strip():
        raise MocapFormatError(path, 'empty file')
    if b'\x00' in data:
        raise MocapFormatError(path, 'binary data, not a text BVH file')
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError:
        text = data.decode('latin-1')
    return parse_bvh(text, source=str(path))


def parse_bvh(text: str, source: str = '<string>') -> Bvh:
    """Parse BVH text (see the module docstring for what is accepted).

    Args:
        text: the whole file.
        source: name used in error messages.

    Raises:
        MocapFormatError: anything malformed, with the reason.
    """
    if '\x00' in text:
        raise MocapFormatError(source, 'binary data, not a text BVH file')
    if not text.strip():
        raise MocapFormatError(source, 'empty file')
    if text.lstrip().split(None, 1)[0].upper() != 'HIERARCHY':
        raise MocapFormatError(source, 'not a BVH file (no HIERARCHY header)')
    match = _MOTION_RE.search(text)
    if match is None:
        raise MocapFormatError(source, 'truncated: no MOTION section')
    joints = _parse_hierarchy(text[:match.start()].split()[1:], source)
    n_channels = sum(len(j.channels) for j in joints)
    frame_time, n_frames, body = _parse_motion_header(text[match.end():], source)
    motion = _parse_motion(body, n_frames, n_channels, joints, source)
    return Bvh(joints=tuple(joints), frame_time_s=frame_time, motion=motion, source=source)


def _parse_hierarchy(tokens: list[str], source: str) -> list[BvhJoint]:
    joints: list[BvhJoint] = []
    pos = 0
    n_channels = 0

    def fail(problem: str) -> MocapFormatError:
        return MocapFormatError(source, f'bad HIERARCHY: {problem}')

    def take() -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise fail('unexpected end (unbalanced braces?)')
        pos += 1
        return tokens[pos - 1]

    def floats(count: int, what: str) -> NDArray[np.float64]:
        values = [take() for _ in range(count)]
        try:
            arr = np.array(values, dtype=float)
        except ValueError as err:
            raise fail(f'non-numeric {what} {values}') from err
        if not np.all(np.isfinite(arr)):
            raise fail(f'non-finite {what} {values}')
        return arr

    def node(parent: int, is_end: bool) -> None:
        nonlocal n_channels
        name_parts = []
        while pos < len(tokens) and tokens[pos] != '{':
            name_parts.append(take())
        if is_end:
            name = f'{joints[parent].name}/End Site'
        elif not name_parts:
            raise fail('a joint without a name')
        else:
            name = ' '.join(name_parts)
        if take() != '{':
            raise fail(f'expected "{{" after {name}')
        if take().upper() != 'OFFSET':
            raise fail(f'{name}: expected OFFSET')
        offset = floats(3, f'OFFSET of {name}')
        channels: tuple[str, ...] = ()
        start = n_channels
        if not is_end and pos < len(tokens) and tokens[pos].upper() == 'CHANNELS':
            take()
            count_text = take()
            try:
                count = int(count_text)
            except ValueError as err:
                raise fail(f'{name}: bad channel count {count_text!r}') from err
            if not 0 <= count <= 6:
                raise fail(f'{name}: channel count {count} outside 0-6')
            channels = tuple(take() for _ in range(count))
            for ch in channels:
                if ch.lower() not in _ROTATION_AXES and ch.lower() not in _POSITION_AXES:
                    raise fail(f'{name}: unknown channel {ch!r}')
            if len({c.lower() for c in channels}) != len(channels):
                raise fail(f'{name}: repeated channel in {channels}')
            n_channels += count
        index = len(joints)
        joints.append(BvhJoint(name, parent, offset, channels, start, is_end))
        while True:
            token = take()
            key = token.upper()
            if key == '}':
                return
            if is_end:
                raise fail(f'{name}: unexpected {token!r} in End Site')
            if key == 'JOINT':
                node(index, False)
            elif key == 'END':
                if take().upper() != 'SITE':
                    raise fail(f'{name}: "End" not followed by "Site"')
                node(index, True)
            else:
                raise fail(f'{name}: unexpected {token!r}')

    if not tokens:
        raise fail('no ROOT')
    while pos < len(tokens):
        key = take().upper()
        if key != 'ROOT':
            raise fail(f'expected ROOT, found {tokens[pos - 1]!r}')
        node(-1, False)
    if not joints:
        raise fail('no ROOT')
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise fail(f'duplicate joint names {dup}')
    return joints


def _parse_motion_header(rest: str, source: str) -> tuple[float, int, str]:
    match = _HEADER_RE.match(rest)
    if match is None:
        head = rest.strip().splitlines()[:2]
        if not head:
            raise MocapFormatError(source, 'truncated: MOTION without Frames / Frame Time')
        raise MocapFormatError(source, f'bad MOTION header {" / ".join(h.strip() for h in head)!r}')
    try:
        n_frames = int(match.group(1))
        frame_time = float(match.group(2))
    except ValueError as err:
        raise MocapFormatError(source, f'bad MOTION header: {err}') from err
    if n_frames < 1:
        raise MocapFormatError(source, f'Frames: {n_frames}: no motion data')
    if not (np.isfinite(frame_time) and frame_time > 0.0):
        raise MocapFormatError(source, f'Frame Time {frame_time} s is not positive')
    return frame_time, n_frames, rest[match.end():]


def _parse_motion(
    body: str, n_frames: int, n_channels: int, joints: list[BvhJoint], source: str,
) -> NDArray[np.float64]:
    if n_channels == 0:
        raise MocapFormatError(source, 'the hierarchy declares no channels')
    tokens = body.split()
    expected = n_frames * n_channels
    if len(tokens) != expected:
        _diagnose_count(body, n_frames, n_channels, source)
    try:
        values = np.array(tokens, dtype=float)
    except ValueError:
        for k, token in enumerate(tokens):
            try:
                float(token)
            except ValueError:
                frame, col = divmod(k, n_channels)
                raise MocapFormatError(
                    source, f'non-numeric value {token[:20]!r} in frame {frame}, '
                    f'channel {_channel_name(joints, col)}') from None
        raise  # pragma: no cover - float() and numpy agree on every token
    motion = values.reshape(n_frames, n_channels)
    bad = ~np.isfinite(motion)
    if bad.any():
        frame, col = (int(v) for v in np.argwhere(bad)[0])
        raise MocapFormatError(
            source, f'non-finite value (NaN/inf) in frame {frame}, channel '
            f'{_channel_name(joints, col)} ({int(bad.any(axis=1).sum())} frames affected)')
    return motion


def _diagnose_count(body: str, n_frames: int, n_channels: int, source: str) -> None:
    rows = [line.split() for line in body.splitlines()]
    rows = [r for r in rows if r]
    for k, row in enumerate(rows[:n_frames]):
        if len(row) != n_channels:
            where = 'truncated: ' if k == len(rows) - 1 and len(row) < n_channels else ''
            raise MocapFormatError(
                source, f'{where}frame {k} has {len(row)} values, the hierarchy declares '
                f'{n_channels} channels')
    if len(rows) < n_frames:
        raise MocapFormatError(
            source, f'truncated: header says {n_frames} frames, file has {len(rows)}')
    raise MocapFormatError(
        source, f'header says {n_frames} frames, file has {len(rows)} rows of values')


def _channel_name(joints: list[BvhJoint], column: int) -> str:
    for joint in joints:
        if joint.channel_start <= column < joint.channel_start + len(joint.channels):
            return f'{joint.name}.{joint.channels[column - joint.channel_start]}'
    return str(column)  # pragma: no cover - column is always inside some joint


# ---------------------------------------------------------------------------------------
# Skeleton -> canonical joints

def _norm(name: str) -> str:
    return re.sub(r'[^a-z0-9]', '', name.lower())


def _side_names(bases: tuple[str, ...], side: str) -> list[str]:
    prefixes = ('r', 'right') if side == 'right' else ('l', 'left')
    return [p + b for b in bases for p in prefixes] + [b + p for b in bases for p in prefixes]


_LEG_BASES = {
    'hip': ('thigh', 'upleg', 'upperleg', 'hip', 'femur'),
    'knee': ('shin', 'leg', 'knee', 'lowerleg', 'tibia', 'calf', 'shank'),
    'ankle': ('foot', 'ankle'),
}
_PELVIS_NAMES = ('hip', 'hips', 'pelvis', 'root')
_NECK_NAMES = ('neck', 'lowerneck', 'neckbase', 'neck1', 'neck01', 'cervical')
_NECK_FALLBACK = ('head',)
HEEL_BACK_FRACTION = 0.25
"""Estimated heel: behind the ankle by this fraction of the ankle-to-toe horizontal distance,
at the toe's height, in the rest pose, rigidly attached to the foot."""


def _find(bvh: Bvh, candidates: list[str] | tuple[str, ...]) -> int | None:
    by_norm: dict[str, int] = {}
    for i, joint in enumerate(bvh.joints):
        if not joint.end_site:
            by_norm.setdefault(_norm(joint.name), i)
    for cand in candidates:
        if cand in by_norm:
            return by_norm[cand]
    return None


def _toe_of(bvh: Bvh, ankle: int) -> int | None:
    node = ankle
    while True:
        kids = bvh.children(node)
        if not kids:
            return node if node != ankle else None
        node = kids[0]


def find_leg_joints(bvh: Bvh) -> dict[str, int]:
    """Map canonical joint names to node indices of ``bvh`` (heel excluded).

    Raises:
        JointNameError: a leg joint is missing or the chain is not hip -> knee -> ankle.
    """
    found: dict[str, int] = {}
    missing = []
    for side in ('right', 'left'):
        for part, bases in _LEG_BASES.items():
            index = _find(bvh, _side_names(bases, side))
            if index is None:
                missing.append(f'{side}_{part}')
            else:
                found[f'{side}_{part}'] = index
    if missing:
        names = [j.name for j in bvh.joints if not j.end_site][:30]
        raise JointNameError(
            f'{bvh.source}: missing leg joints {missing} (expected names such as rThigh/rShin/'
            f'rFoot or RightUpLeg/RightLeg/RightFoot; found {names})')
    for side in ('right', 'left'):
        hip, knee, ankle = (found[f'{side}_{p}'] for p in ('hip', 'knee', 'ankle'))
        if hip not in bvh.ancestors(knee) or knee not in bvh.ancestors(ankle):
            raise JointNameError(
                f'{bvh.source}: {side} leg joints {bvh.joints[hip].name}, {bvh.joints[knee].name}, '
                f'{bvh.joints[ankle].name} are not one chain')
        toe = _toe_of(bvh, ankle)
        if toe is None:
            raise JointNameError(
                f'{bvh.source}: {side} foot {bvh.joints[ankle].name} has no toe end')
        found[f'{side}_toe'] = toe
    pelvis = _find(bvh, _PELVIS_NAMES)
    found['pelvis'] = pelvis if pelvis is not None else bvh.ancestors(found['right_hip'])[0]
    neck = _find(bvh, _NECK_NAMES)
    if neck is None:
        neck = _find(bvh, _NECK_FALLBACK)
    if neck is None:
        raise JointNameError(f'{bvh.source}: no neck or head joint for the trunk')
    found['neck'] = neck
    return found


def bvh_to_trial(bvh: Bvh, *, unit: str | None = None) -> MocapTrial:
    """Canonical joint-centre paths of a parsed BVH (see ``read_bvh``).

    Raises:
        JointNameError: missing leg, neck or toe joints.
        GaitInputError: unknown unit, undetectable unit or up axis.
    """
    source = Path(bvh.source).name
    nodes = find_leg_joints(bvh)
    rest = bvh.forward_kinematics(sorted(set(nodes.values())), rest=True)
    rest = {name: rest[i][0] for name, i in nodes.items()}
    notes: list[str] = []
    def length(top: str, bottom: str) -> float:
        return float(np.mean([np.linalg.norm(rest[f'{s}_{top}'] - rest[f'{s}_{bottom}'])
                              for s in ('right', 'left')]))

    leg = length('hip', 'ankle')
    hip_rest = 0.5 * (rest['right_hip'] + rest['left_hip'])
    ankle_rest = 0.5 * (rest['right_ankle'] + rest['left_ankle'])
    up = hip_rest - ankle_rest
    up_axis = int(np.argmax(np.abs(up)))
    if not np.isfinite(leg) or leg <= 0 or abs(up[up_axis]) < 0.8 * np.linalg.norm(up):
        raise GaitInputError(f'{source}: the rest pose is not standing (legs not vertical)')
    up_sign = 1 if up[up_axis] > 0 else -1
    if unit is None:
        unit_name, scale = detect_unit(float(leg), source)
        notes.append(f'length unit {unit_name} detected from the leg length ({leg:.4g} units)')
    else:
        unit_name, scale = unit.strip().lower(), unit_scale(unit)
    # Estimated heel, rigidly on the foot: rest rotations are identity, so rest offsets from
    # the ankle are also the offsets in the ankle's frame.
    extra = []
    for side in ('right', 'left'):
        toe = rest[f'{side}_toe'] - rest[f'{side}_ankle']
        vertical = np.zeros(3)
        vertical[up_axis] = toe[up_axis]
        heel = -HEEL_BACK_FRACTION * (toe - vertical) + vertical
        extra.append(BvhJoint(f'{side}_heel (estimated)', nodes[f'{side}_ankle'], heel, (), 0,
                              True))
    base = len(bvh.joints)
    full = replace(bvh, joints=bvh.joints + tuple(extra))
    nodes['right_heel'], nodes['left_heel'] = base, base + 1
    notes.append(f'heel estimated on the foot, {HEEL_BACK_FRACTION:.0%} of the ankle-to-toe '
                 'length behind the ankle at toe height (the skeleton has no heel)')
    pos = full.forward_kinematics(sorted(set(nodes.values())))
    joints = {name: pos[i] * scale for name, i in nodes.items()}
    segs = [joints[f'{s}_{b}'] - joints[f'{s}_{a}'] for s in ('right', 'left')
            for a, b in (('hip', 'knee'), ('knee', 'ankle'))]
    segs.append(joints['neck'] - joints['pelvis'])
    rot_cols = [j.channel_start + k for j in bvh.joints for k, c in enumerate(j.channels)
                if c.lower() in _ROTATION_AXES]
    dropped, drop_notes = detect_start_frames(segs, bvh.motion[:, rot_cols], 1.0 / bvh.frame_time_s)
    notes = list(drop_notes) + notes
    keep = np.arange(len(dropped), bvh.n_frames)
    thigh = length('knee', 'hip')
    shin = length('ankle', 'knee')
    height = float(leg * scale / SEED_HIP_TO_ANKLE_FRACTION)
    notes.append(f'height {height:.2f} m estimated from the skeleton leg length (hip-to-ankle '
                 f'{leg * scale:.3f} m = {SEED_HIP_TO_ANKLE_FRACTION:.4f} H)')
    return MocapTrial(
        source=source,
        rate_hz=1.0 / bvh.frame_time_s,
        times_s=keep * bvh.frame_time_s,
        joints={name: arr[keep] for name, arr in joints.items()},
        up_axis=up_axis,
        unit_scale=scale,
        dropped_frames=dropped,
        notes=tuple(notes),
        unit=unit_name,
        up_sign=up_sign,
        height_m=height,
        thigh_length_m=float(thigh * scale),
        shin_length_m=float(shin * scale),
        n_file_frames=bvh.n_frames,
    )


def read_bvh(path: str | Path, *, unit: str | None = None) -> MocapTrial:
    """Read a BVH file into a ``MocapTrial``.

    Args:
        path: the ``.bvh`` file.
        unit: length unit of the file (``'m'``, ``'cm'``, ``'mm'``, ``'in'``, ``'cmu'``); None
            detects it from the leg length.

    Raises:
        MocapFormatError: missing, empty, binary, truncated or malformed file.
        JointNameError: missing leg joints.
        GaitInputError: unknown or undetectable unit.
    """
    return bvh_to_trial(load_bvh(path), unit=unit)
