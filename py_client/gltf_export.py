"""glTF 2.0 binary (.glb) of rollouts: skinned characters through the Rust exporter, and a
minimal NumPy writer of animated body positions as the fallback.

``export_characters`` writes one skinned character per ``q`` rollout (MuJoCo ``qpos`` of an
MJCF model) with ``target/release/export-clip`` (crates/motion: an armature whose joints carry
rotation and translation channels, and a box mesh along its bones; one skin, mesh and colour
per character, node names prefixed with the character's name), so that Blender and three.js
show the bodies moving as simulated.

``write_glb`` (the fallback where only body positions are known, or the exporter is not
built): each body becomes a node carrying a small octahedron mesh, animated by a translation
channel (LINEAR interpolation) through its world positions; a second character (for instance
the reference) can be written beside the first under its own root node. Units: metres, Z up
converted to glTF's Y up (x, y, z) -> (x, z, -y).
"""

from __future__ import annotations

import json
import struct
import subprocess
import tempfile
from pathlib import Path

import numpy as np

#: The Rust exporter (``cargo build --release -p motion``; ``make train`` builds it).
EXPORT_CLIP = Path(__file__).resolve().parent.parent / "target" / "release" / "export-clip"

_OCTA = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
_OCTA_IDX = np.array(
    [0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5], np.uint16
)


def z_up_to_y_up(p: np.ndarray) -> np.ndarray:
    """(x, y, z) Z-up -> (x, z, -y) Y-up, on the last axis."""
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def write_glb(
    path: Path,
    times: np.ndarray,
    characters: dict[str, np.ndarray],
    body_names: list[str] | None = None,
    radius: float = 0.04,
) -> Path:
    """Write `characters` (name -> body positions [T, B, 3], Z up, m) animated at `times`
    (s, [T]) to the .glb file `path`."""
    times = np.asarray(times, np.float32)
    blob = bytearray()
    buffer_views: list[dict] = []
    accessors: list[dict] = []

    def add(data: np.ndarray, target: int | None, acc: dict) -> int:
        while len(blob) % 4:
            blob.append(0)
        view = {"buffer": 0, "byteOffset": len(blob), "byteLength": data.nbytes}
        if target is not None:
            view["target"] = target
        blob.extend(data.tobytes())
        buffer_views.append(view)
        accessors.append({"bufferView": len(buffer_views) - 1, **acc})
        return len(accessors) - 1

    verts = _OCTA * radius
    pos_acc = add(
        verts,
        34962,
        {
            "componentType": 5126,
            "count": len(verts),
            "type": "VEC3",
            "min": verts.min(0).tolist(),
            "max": verts.max(0).tolist(),
        },
    )
    idx_acc = add(
        _OCTA_IDX, 34963, {"componentType": 5123, "count": len(_OCTA_IDX), "type": "SCALAR"}
    )
    time_acc = add(
        times,
        None,
        {
            "componentType": 5126,
            "count": len(times),
            "type": "SCALAR",
            "min": [float(times.min())],
            "max": [float(times.max())],
        },
    )
    colours = [[0.2, 0.4, 0.9, 1.0], [0.9, 0.4, 0.2, 1.0], [0.3, 0.8, 0.3, 1.0]]
    materials = []
    meshes = []
    nodes: list[dict] = []
    scene_nodes = []
    samplers = []
    channels = []
    for c, (name, pos) in enumerate(characters.items()):
        pos = z_up_to_y_up(np.asarray(pos, np.float32))
        materials.append(
            {"name": name, "pbrMetallicRoughness": {"baseColorFactor": colours[c % len(colours)]}}
        )
        meshes.append(
            {
                "name": name,
                "primitives": [
                    {"attributes": {"POSITION": pos_acc}, "indices": idx_acc, "material": c}
                ],
            }
        )
        children = []
        for b in range(pos.shape[1]):
            track = np.ascontiguousarray(pos[:, b])
            acc = add(track, None, {"componentType": 5126, "count": len(track), "type": "VEC3"})
            label = body_names[b] if body_names and b < len(body_names) else f"body{b}"
            nodes.append({"name": f"{name}/{label}", "mesh": c, "translation": track[0].tolist()})
            node_id = len(nodes) - 1
            children.append(node_id)
            samplers.append({"input": time_acc, "output": acc, "interpolation": "LINEAR"})
            channels.append(
                {"sampler": len(samplers) - 1, "target": {"node": node_id, "path": "translation"}}
            )
        nodes.append({"name": name, "children": children})
        scene_nodes.append(len(nodes) - 1)
    doc = {
        "asset": {"version": "2.0", "generator": "py_client/gltf_export.py"},
        "scene": 0,
        "scenes": [{"nodes": scene_nodes}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "animations": [{"name": "rollout", "samplers": samplers, "channels": channels}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": buffer_views,
        "accessors": accessors,
    }
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * ((4 - len(js) % 4) % 4)
    while len(blob) % 4:
        blob.append(0)
    total = 12 + 8 + len(js) + 8 + len(blob)
    path = Path(path)
    with open(path, "wb") as f:
        f.write(struct.pack("<III", 0x46546C67, 2, total))
        f.write(struct.pack("<II", len(js), 0x4E4F534A))
        f.write(js)
        f.write(struct.pack("<II", len(blob), 0x004E4942))
        f.write(bytes(blob))
    return path


def export_characters(
    path: Path,
    model_path: Path,
    characters: dict[str, np.ndarray],
    fps: float,
    binary: Path = EXPORT_CLIP,
) -> Path:
    """Write `characters` (name -> ``q`` [T, nq], MuJoCo ``qpos`` rows of the MJCF at
    `model_path`, `fps` rows per second) as skinned characters in one .glb at `path`, through
    the Rust exporter `binary` (module docs). Names must be distinct file stems (``policy``,
    ``reference``). Raises FileNotFoundError when the exporter is not built, RuntimeError with
    its one-line message when it refuses the input."""
    binary = Path(binary)
    if not binary.is_file():
        raise FileNotFoundError(f"{binary} is not built (cargo build --release -p motion)")
    with tempfile.TemporaryDirectory(prefix="export-characters-") as tmp:
        inputs = []
        for name, q in characters.items():
            npz = Path(tmp) / f"{name}.npz"
            np.savez(npz, q=np.asarray(q, np.float64), fps=np.float64(fps))
            inputs.append(str(npz))
        cmd = [str(binary), str(model_path), *inputs, str(path)]
        done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        raise RuntimeError(lines[-1] if lines else f"{binary} exited with {done.returncode}")
    return Path(path)


def read_glb(path: Path) -> tuple[dict, bytes]:
    """(JSON document, binary chunk) of a .glb file (for tests and checks)."""
    data = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<III", data, 0)
    if magic != 0x46546C67 or version != 2 or total != len(data):
        raise ValueError(f"{path}: not a glTF 2.0 binary")
    jlen, jtype = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    return doc, data[28 + jlen : 28 + jlen + blen]
