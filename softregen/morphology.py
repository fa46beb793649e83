"""Morphology arrays: validation, connected pieces, voxel counts, and Voxelyze/VoxCad files.

A morphology is a uint8 array ``m[z, y, x]`` of cell type ids (0 empty, 1 soft, 2 bone,
3 muscle, 4 counter-phase muscle; see ``softregen.materials``) with z up, against gravity.
The paper's 2D robots are flat sheets of shape (1, 7, 7); its 3D robots live on a 9x9x9
growth grid of which the inner 7x7x7 is simulated.

The ``.vxa`` encoding is Voxelyze's ``<Structure>``: one ``<Layer>`` per z, each a string of
one digit per voxel, row-major over y then x, so a robot of ours opens in VoxCad and a
VoxCad robot comes back in.
"""

from __future__ import annotations

import base64
import os
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np

from .materials import CELL_TYPES, NUM_CELL_TYPES


class MorphologyError(ValueError):
    """A morphology array or file that is not a valid robot body."""


def validate(m, *, name: str = "morphology") -> np.ndarray:
    """Return ``m`` as a C-contiguous uint8 (Z, Y, X) array, or raise MorphologyError.

    Rejects anything that is not 3-dimensional, has a zero-size axis, is not an integer
    dtype, or holds ids outside 0-4. Nothing is coerced silently: floats are an error even
    when integral, since a float body is almost always an un-argmaxed network output.
    """
    arr = np.asarray(m)
    if arr.ndim != 3:
        raise MorphologyError(
            f"{name} must be a 3-D array m[z, y, x], got shape {arr.shape} "
            f"(a 2-D sheet is shape (1, Y, X))"
        )
    if 0 in arr.shape:
        raise MorphologyError(f"{name} has an empty axis: shape {arr.shape}")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise MorphologyError(f"{name} must hold integer cell type ids, got dtype {arr.dtype}")
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi >= NUM_CELL_TYPES:
        bad = sorted(set(np.unique(arr[(arr < 0) | (arr >= NUM_CELL_TYPES)]).tolist()))
        raise MorphologyError(
            f"{name} holds unknown cell type ids {bad}; ids are 0-{NUM_CELL_TYPES - 1} "
            f"({', '.join(m.name for m in CELL_TYPES)})"
        )
    return np.ascontiguousarray(arr, dtype=np.uint8)


def validate_batch(ms, *, name: str = "morphologies") -> list[np.ndarray]:
    """Validate a sequence of morphologies (or a 4-D array, one body per leading index)."""
    if isinstance(ms, np.ndarray) and ms.ndim == 4:
        ms = list(ms)
    try:
        items = list(ms)
    except TypeError:
        raise MorphologyError(f"{name} must be a sequence of 3-D arrays, got {type(ms).__name__}") from None
    return [validate(m, name=f"{name}[{i}]") for i, m in enumerate(items)]


# Face neighbours only: Voxelyze joins voxels by beams across shared faces.
_FACE_STRUCTURE = np.zeros((3, 3, 3), dtype=bool)
_FACE_STRUCTURE[1, 1, :] = _FACE_STRUCTURE[1, :, 1] = _FACE_STRUCTURE[:, 1, 1] = True


def components(m) -> tuple[np.ndarray, int]:
    """Face-connected pieces of the non-empty voxels.

    Returns ``(labels, n)``: an int32 array of m's shape, 0 where empty and 1..n per piece
    (numbered in raster order of each piece's first voxel), and the number of pieces.
    """
    from scipy import ndimage

    arr = validate(m)
    labels, n = ndimage.label(arr > 0, structure=_FACE_STRUCTURE)
    return labels.astype(np.int32), int(n)


def largest_component(m) -> np.ndarray:
    """The morphology with every piece but the largest emptied (ties: the first in raster order)."""
    arr = validate(m)
    labels, n = components(arr)
    if n <= 1:
        return arr.copy()
    sizes = np.bincount(labels.ravel())[1:]
    keep = 1 + int(np.argmax(sizes))
    return np.where(labels == keep, arr, 0).astype(np.uint8)


def counts(m) -> dict[str, int]:
    """Number of voxels of each cell type, by material name (empty included)."""
    arr = validate(m)
    c = np.bincount(arr.ravel(), minlength=NUM_CELL_TYPES)
    return {mat.name: int(c[mat.id]) for mat in CELL_TYPES}


def num_voxels(m) -> int:
    """Number of non-empty voxels (the paper's voxel cost counts these)."""
    return int(np.count_nonzero(validate(m)))


PLANAR, THREE_D = "planar", "three-dimensional"  # the paper's two groups of 3D robots (section 3.2)


def body_group(m) -> str:
    """The paper's split of 3D robots (section 3.2) by a stated rule: ``"planar"`` when the body
    is one voxel thick along some axis (its bounding box is 1 voxel along x, y or z), else
    ``"three-dimensional"``; ``"empty"`` for a body with no voxels."""
    arr = validate(m)
    if not arr.any():
        return "empty"
    return PLANAR if min(crop(arr).shape) == 1 else THREE_D


def crop(m) -> np.ndarray:
    """Smallest box holding every non-empty voxel (an empty body stays its own shape)."""
    arr = validate(m)
    nz = np.argwhere(arr)
    if nz.size == 0:
        return arr.copy()
    lo, hi = nz.min(0), nz.max(0) + 1
    return arr[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]].copy()


# --- Voxelyze <Layer> strings -------------------------------------------------------------

def to_layers(m) -> list[str]:
    """One digit string per z layer, row-major over y then x (Voxelyze's ASCII_READABLE)."""
    arr = validate(m)
    return ["".join(map(str, layer.ravel().tolist())) for layer in arr]


def from_layers(layers, shape_zyx) -> np.ndarray:
    """Inverse of ``to_layers``: parse digit strings into a (Z, Y, X) morphology."""
    z, y, x = (int(s) for s in shape_zyx)
    if len(layers) != z:
        raise MorphologyError(f"expected {z} layers for shape {tuple(shape_zyx)}, got {len(layers)}")
    rows = []
    for k, s in enumerate(layers):
        s = s.strip()
        if len(s) != y * x:
            raise MorphologyError(f"layer {k} has {len(s)} digits, expected {y}*{x} = {y * x}")
        if not s.isdigit():
            raise MorphologyError(f"layer {k} holds non-digit characters: {s[:40]!r}")
        rows.append(np.frombuffer(s.encode("ascii"), dtype=np.uint8) - ord("0"))
    return validate(np.stack(rows).reshape(z, y, x), name="layers")


# --- .vxa files ------------------------------------------------------------------------------

def _material_xml(mat) -> str:
    r, g, b = mat.colour
    return (
        f'      <Material ID="{mat.id}">\n'
        f"        <MatType>0</MatType>\n"
        f"        <Name>{mat.name}</Name>\n"
        f"        <Display><Red>{r:.3f}</Red><Green>{g:.3f}</Green><Blue>{b:.3f}</Blue>"
        f"<Alpha>1</Alpha></Display>\n"
        f"        <Mechanical>\n"
        f"          <MatModel>0</MatModel>\n"
        f"          <Elastic_Mod>{mat.youngs_modulus:g}</Elastic_Mod>\n"
        f"          <Plastic_Mod>0</Plastic_Mod><Yield_Stress>0</Yield_Stress>\n"
        f"          <FailModel>0</FailModel><Fail_Stress>0</Fail_Stress><Fail_Strain>0</Fail_Strain>\n"
        f"          <Density>{mat.density:g}</Density>\n"
        f"          <Poissons_Ratio>{mat.poisson_ratio:g}</Poissons_Ratio>\n"
        f"          <CTE>{mat.cte:g}</CTE>\n"
        f"          <uStatic>{mat.static_friction:g}</uStatic>\n"
        f"          <uDynamic>{mat.kinetic_friction:g}</uDynamic>\n"
        f"        </Mechanical>\n"
        f"      </Material>\n"
    )


def vxa_text(m, *, sim_time: float = 0.55, settle_time: float = 0.05) -> str:
    """A complete Voxelyze .vxa document for morphology ``m`` with the paper's settings."""
    arr = validate(m)
    z, y, x = arr.shape
    palette = "".join(_material_xml(mat) for mat in CELL_TYPES[1:])
    layers = "".join(f"        <Layer><![CDATA[{s}]]></Layer>\n" for s in to_layers(arr))
    return f"""<?xml version="1.0" encoding="ISO-8859-1"?>
<VXA Version="1.0">
  <Simulator>
    <Integration><Integrator>0</Integrator><DtFrac>0.9</DtFrac></Integration>
    <Damping><BondDampingZ>1</BondDampingZ><ColDampingZ>0.8</ColDampingZ><SlowDampingZ>0.001</SlowDampingZ></Damping>
    <Collisions><SelfColEnabled>1</SelfColEnabled><ColSystem>3</ColSystem><CollisionHorizon>2</CollisionHorizon></Collisions>
    <StopCondition><StopConditionType>2</StopConditionType><StopConditionValue>{sim_time:g}</StopConditionValue><InitCmTime>{settle_time:g}</InitCmTime></StopCondition>
  </Simulator>
  <Environment>
    <Gravity><GravEnabled>1</GravEnabled><GravAcc>-27.468</GravAcc><FloorEnabled>1</FloorEnabled></Gravity>
    <Thermal><TempEnabled>1</TempEnabled><TempAmp>39</TempAmp><TempBase>25</TempBase><VaryTempEnabled>1</VaryTempEnabled><TempPeriod>0.025</TempPeriod></Thermal>
  </Environment>
  <VXC Version="0.94">
    <Lattice><Lattice_Dim>0.001</Lattice_Dim></Lattice>
    <Voxel><Vox_Name>BOX</Vox_Name><X_Squeeze>1</X_Squeeze><Y_Squeeze>1</Y_Squeeze><Z_Squeeze>1</Z_Squeeze></Voxel>
    <Palette>
{palette}    </Palette>
    <Structure Compression="ASCII_READABLE">
      <X_Voxels>{x}</X_Voxels>
      <Y_Voxels>{y}</Y_Voxels>
      <Z_Voxels>{z}</Z_Voxels>
      <Data>
{layers}      </Data>
    </Structure>
  </VXC>
</VXA>
"""


def write_vxa(m, path, **settings) -> Path:
    """Write ``m`` as a .vxa file (atomically: a temporary file, then a rename)."""
    path = Path(path)
    text = vxa_text(m, **settings)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="iso-8859-1")
    os.replace(tmp, path)
    return path


def _decode_layer(text: str, compression: str, n: int, k: int, path) -> np.ndarray:
    text = (text or "").strip()
    if compression in ("ASCII_READABLE", ""):
        if len(text) != n or not text.isdigit():
            raise MorphologyError(f"{path}: layer {k} should be {n} digits, got {text[:40]!r}")
        return np.frombuffer(text.encode("ascii"), dtype=np.uint8) - ord("0")
    if compression in ("BASE64", "ZLIB", "BASE64_ZLIB"):
        try:
            raw = base64.b64decode(text)
            if "ZLIB" in compression:
                raw = zlib.decompress(raw)
        except (ValueError, zlib.error) as e:
            raise MorphologyError(f"{path}: layer {k} is not valid {compression} data ({e})") from None
        if len(raw) != n:
            raise MorphologyError(f"{path}: layer {k} decodes to {len(raw)} bytes, expected {n}")
        return np.frombuffer(raw, dtype=np.uint8).copy()
    raise MorphologyError(f"{path}: unsupported <Structure> compression {compression!r}")


def read_vxa(path) -> np.ndarray:
    """Read the morphology of a Voxelyze/VoxCad .vxa (or .vxc) file.

    Understands the ASCII_READABLE and base64(/zlib) layer encodings. Material ids must be
    the paper's 0-4; a file using other palette ids raises a MorphologyError naming them.
    """
    path = Path(path)
    if not path.is_file():
        raise MorphologyError(f"{path}: no such file" if not path.exists() else f"{path}: a folder, not a .vxa file")
    if path.stat().st_size == 0:
        raise MorphologyError(f"{path}: empty (it should be a VXA/XML robot file)")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        from .files import sniff

        seen = sniff(path)
        if seen == "XML text":
            raise MorphologyError(f"{path}: truncated or damaged VXA/XML file ({e})") from None
        raise MorphologyError(f"{path}: not a VXA/XML robot file: it holds {seen}") from None
    structure = root.find(".//Structure")
    if structure is None:
        raise MorphologyError(f"{path}: no <Structure> element, so no robot to read")
    try:
        x, y, z = (int(structure.findtext(tag)) for tag in ("X_Voxels", "Y_Voxels", "Z_Voxels"))
    except (TypeError, ValueError):
        raise MorphologyError(f"{path}: <Structure> lacks integer X_Voxels/Y_Voxels/Z_Voxels") from None
    layers = structure.findall("./Data/Layer")
    if len(layers) != z:
        raise MorphologyError(f"{path}: Z_Voxels is {z} but the file has {len(layers)} <Layer> elements")
    compression = structure.get("Compression", "ASCII_READABLE")
    data = np.stack([_decode_layer(el.text, compression, x * y, k, path) for k, el in enumerate(layers)])
    return validate(data.reshape(z, y, x), name=str(path))


def load_reference(path, robot_id: str) -> np.ndarray:
    """One robot of a Voxelyze reference file (``reference/voxelyze/*_calibration.json``)."""
    import json

    from .files import BadFile, load_json

    try:
        robots = load_json(path, what="a reference file (a JSON object with a 'robots' list)", keys=("robots",))["robots"]
    except BadFile as e:
        raise MorphologyError(str(e)) from None
    for robot in robots if isinstance(robots, list) else ():
        if isinstance(robot, dict) and robot.get("id") == robot_id:
            try:
                return from_layers(robot["layers"], robot["shape_zyx"])
            except (KeyError, TypeError, ValueError) as e:
                raise MorphologyError(f"{path}: robot {robot_id!r} is not a layered robot ({e})") from None
    raise MorphologyError(f"{path}: no robot with id {robot_id!r}")


def load(path) -> np.ndarray:
    """Load a morphology from a .vxa/.vxc or .npy file, or ``FILE.json#ID`` for a reference robot."""
    if isinstance(path, str) and ".json#" in path:
        file, robot_id = path.split("#", 1)
        return load_reference(file, robot_id)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".vxa", ".vxc"):
        return read_vxa(path)
    if suffix == ".npy":
        from .files import BadFile, load_npy

        try:
            arr = load_npy(path, what="a .npy morphology")
        except BadFile as e:
            raise MorphologyError(str(e)) from None
        return validate(arr, name=str(path))
    raise MorphologyError(
        f"{path}: unknown robot file type {suffix!r}; use .vxa, .vxc, .npy or FILE.json#ROBOT_ID")


def save(m, path) -> Path:
    """Save a morphology as .vxa/.vxc or .npy, by the file's suffix."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".vxa", ".vxc"):
        return write_vxa(m, path)
    if suffix == ".npy":
        arr = validate(m)
        tmp = path.with_name(path.name + ".tmp.npy")
        np.save(tmp, arr)
        os.replace(tmp, path)
        return path
    raise MorphologyError(f"{path}: unknown robot file type {suffix!r}; use .vxa, .vxc or .npy")
