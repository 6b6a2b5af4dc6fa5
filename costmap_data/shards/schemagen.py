"""Generate the JSON Schema documents of the shard kinds (``costmap_data/schemas/*.schema.json``).

The schemas describe the *description* of a shard that :func:`costmap_data.shards.describe.describe` builds::

    {"attrs": {root attributes; config/inputs parsed from JSON},
     "datasets": {name: {"dtype": "int64"|"float16"|"bool"|"packed-uint8"|"str"|…, "shape": [N, …],
                         "chunks": [...]|null, "codec": "zstd"|…, "attrs": {"sha256", "nbytes", …}}},
     "groups": {name: {"attrs": {...}, "datasets": {...}}}}

The tables below are the file contracts of ``docs/ARCHITECTURE.md`` ("Files between stages"). Regenerate with
``python -m costmap_data.shards.schemagen`` (writes the package copies and the top-level ``schemas/`` copies);
a test checks the committed files equal this output.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from costmap_data.shards.digest import PACKED_UINT8
from costmap_data.shards.layout import (
    LABELED,
    LABELED_TARGETS,
    RAW_FRAMES,
    RAW_SERIES,
    SCHEMA_FILES,
    SCHEMAS,
    SYNCED,
    TRUTH_SCHEMA,
    labeled_target_columns,
)

INT = ["int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"]
FLOAT = ["float16", "float32", "float64"]
I8 = ["int64"]
F8 = ["float64"]
MASK = ["uint8", "bool"]

# name -> (dtypes, trailing shape); None in a trailing shape = any length
Spec = dict[str, tuple[list[str], tuple[int | None, ...]]]


def _dataset(dtypes: list[str], trail: tuple[int | None, ...]) -> dict[str, Any]:
    items: list[dict[str, Any]] = [{"type": "integer", "minimum": 0}]
    items += [{"type": "integer", "minimum": 0} if d is None else {"const": d} for d in trail]
    out: dict[str, Any] = {
        "type": "object",
        "required": ["dtype", "shape", "attrs"],
        "properties": {
            "dtype": {"enum": dtypes},
            "shape": {"type": "array", "prefixItems": items, "items": False, "minItems": len(items)},
            "attrs": {"$ref": "#/$defs/dataset_attrs"},
        },
    }
    if dtypes == [PACKED_UINT8]:  # a packed bytes column: its blob named in the description and the attributes
        out["required"] = ["dtype", "shape", "attrs", "blob"]
        out["properties"]["blob"] = STR
        out["properties"]["attrs"] = {"allOf": [{"$ref": "#/$defs/dataset_attrs"}, PACKED_ATTRS]}
    return out


def _datasets(required: Spec, optional: Spec | None = None) -> dict[str, Any]:
    props = {k: _dataset(*v) for k, v in {**required, **(optional or {})}.items()}
    return {
        "type": "object",
        "required": sorted(required),
        "properties": props,
        "additionalProperties": {"$ref": "#/$defs/any_dataset"},
    }


def _attrs(required: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "required": sorted(required), "properties": dict(required)}


STR = {"type": "string"}
PACKED_ATTRS = {"type": "object", "required": ["layout", "blob"],
                "properties": {"layout": {"const": "packed-bytes"}, "blob": STR}}
"""Attributes of a packed bytes column's extents (:mod:`costmap_data.shards.packed`)."""
INTEGER = {"type": "integer"}
NUMBER = {"type": "number"}
SIZE2 = {"type": "array", "items": {"type": "integer", "minimum": 1}, "minItems": 2, "maxItems": 2}

COMMON_ATTRS: dict[str, Any] = {
    "producer": {"type": "string", "pattern": "^costmap-data "},
    "producer_version": STR,
    "config": {"type": "object"},
    "inputs": {
        "type": "array",
        "items": {
            "type": "object",
            "required": ["path", "size"],
            "anyOf": [{"required": ["blake3"]}, {"required": ["sha256"]}],
            "properties": {
                "path": STR,
                "blake3": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
                "sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
                "size": {"type": "integer", "minimum": 0},
            },
        },
    },
    "frames": {"type": "integer", "minimum": 0},
    "created_ns": INTEGER,
    "complete": {"const": True},
}
SET_ATTRS: dict[str, Any] = {
    "shard_index": {"type": "integer", "minimum": 0},
    "shard_count": {"type": "integer", "minimum": 1},
    "frame_offset": {"type": "integer", "minimum": 0},
    "set_frames": {"type": "integer", "minimum": 0},
    "set_id": {"type": "string", "pattern": "^[0-9a-f]{32}$"},
}
SOURCE_ATTRS = {"topic": STR, "msgtype": STR, "frame_id": STR}

RAW_FRAMES_DATASETS: Spec = {
    "stamp_ns": (I8, ()),
    "header_stamp_ns": (I8, ()),
    "log_time_ns": (I8, ()),
    "image": ([PACKED_UINT8], ()),
    "image_format": (["str"], ()),
    "width": (["int32"], ()),
    "height": (["int32"], ()),
}
SERIES_GROUPS: dict[str, tuple[Spec, Spec, dict[str, Any]]] = {
    "imu": (
        {
            "stamp_ns": (I8, ()),
            "orientation": (FLOAT, (4,)),
            "angular_velocity": (FLOAT, (3,)),
            "linear_acceleration": (FLOAT, (3,)),
            "orientation_covariance": (FLOAT, (9,)),
            "angular_velocity_covariance": (FLOAT, (9,)),
            "linear_acceleration_covariance": (FLOAT, (9,)),
        },
        {},
        {},
    ),
    "gps": (
        {
            "stamp_ns": (I8, ()),
            "latitude": (F8, ()),
            "longitude": (F8, ()),
            "altitude": (F8, ()),
            "status": (["int8"], ()),
            "service": (["uint16"], ()),
            "position_covariance": (FLOAT, (9,)),
            "position_covariance_type": (["uint8"], ()),
        },
        {},
        {},
    ),
    "odom": (
        {
            "stamp_ns": (I8, ()),
            "position": (FLOAT, (3,)),
            "orientation": (FLOAT, (4,)),
            "linear_velocity": (FLOAT, (3,)),
            "angular_velocity": (FLOAT, (3,)),
            "pose_covariance": (FLOAT, (36,)),
            "twist_covariance": (FLOAT, (36,)),
        },
        {},
        {"child_frame_id": STR},
    ),
    "chassis": (
        {"stamp_ns": (I8, ()), "steering": (FLOAT, ()), "throttle": (FLOAT, ())},
        {"front_brake": (FLOAT, ())},
        {},
    ),  # fmt: skip
    "camera_info": (
        {
            "stamp_ns": (I8, ()),
            "width": (INT, ()),
            "height": (INT, ()),
            "K": (FLOAT, (9,)),
            "D": (FLOAT, (None,)),
            "R": (FLOAT, (9,)),
            "P": (FLOAT, (12,)),
        },
        {},
        {"distortion_model": STR},
    ),
}
SYNCED_DATASETS: Spec = {
    "stamp_ns": (I8, ()),
    "frame_index": (INT, ()),
    "position": (FLOAT, (3,)),
    "quaternion": (FLOAT, (4,)),
    "rpy": (FLOAT, (3,)),
    "velocity_body": (FLOAT, (2,)),
    "yaw_rate": (FLOAT, ()),
    "gap_ns": (INT, ()),
    "nearest_ns": (INT, ()),
    "gps_status": (["int8"], ()),
    "usable": (["bool"], ()),
    "reason": (["uint8"], ()),
}
_GRID = (None, None)
LABELED_DATASETS: Spec = {
    "stamp_ns": (I8, ()),
    "frame_index": (INT, ()),
    **{column: (dtypes, _GRID) for target in LABELED_TARGETS
       for column, dtypes in zip(labeled_target_columns(target), (["float16"], ["uint8"], ["uint8"]), strict=True)},
    "img_H_map": (F8, (3, 3)),
    "img_H_base": (F8, (3, 3)),
    "position": (FLOAT, (3,)),
    "quaternion": (FLOAT, (4,)),
    "rpy": (FLOAT, (3,)),
    "velocity_body": (FLOAT, (2,)),
    "yaw_rate": (FLOAT, ()),
    "gap_ns": (INT, ()),
    "gps_status": (["int8"], ()),
}
LABELED_OPTIONAL_DATASETS: Spec = {
    "image": ([PACKED_UINT8], ()),
}
"""Only with ``images: copy`` (else the image is the raw shards' frame ``frame_index``)."""
TRUTH_GROUP: Spec = {
    "stamp_ns": (I8, ()),
    "position": (FLOAT, (3,)),
    "quaternion": (FLOAT, (4,)),
    "rpy": (FLOAT, (3,)),
    "velocity_body": (FLOAT, (3,)),
    "angular_velocity_body": (FLOAT, (3,)),
    "steering": (FLOAT, ()),
    "throttle": (FLOAT, ()),
}


def _described(schema: dict[str, Any], description: str) -> dict[str, Any]:
    return {**schema, "description": description}


_MATRIX = {"type": "array", "items": {"type": "array", "items": NUMBER}}
LABELED_ATTRS: dict[str, Any] = {
    "run": _described(STR, "name of the run the frames come from"),
    "input_size": _described(SIZE2, "network input [width, height]: the size img_H_map and camera_K refer to"),
    "output_size": _described(SIZE2, "image-plane target [width, height]"),
    "td_resolution": _described(NUMBER, "top-down grid resolution, m per pixel"),
    "raw_frames": _described(STR, "the run's raw-frames folder relative to the shard's folder (../../raw/<run>)"),
    "raw_set_id": _described({"type": "string", "pattern": "^([0-9a-f]{32})?$"},
                             "set_id of the raw shards the frames were labelled from"),
}
"""Root attributes every labelled shard has (read by ``costmap_data.label.dataset.LabeledAttrs``)."""
LABELED_OPTIONAL_ATTRS: dict[str, Any] = {
    "td_size": _described(SIZE2, "top-down target [width, height]; absent = output_size"),
    "camera_K": _described({**_MATRIX, "minItems": 3, "maxItems": 3},
                           "(3, 3) camera intrinsics at input_size (OpenCV pixel convention)"),
    "camera_D": _described({"type": "array", "items": NUMBER}, "plumb_bob distortion k1, k2, p1, p2, k3"),
    "camera_size": _described(SIZE2, "full camera resolution [width, height]"),
    "base_T_camera": _described({**_MATRIX, "minItems": 4, "maxItems": 4},
                                "(4, 4) camera optical frame -> base_link transform"),
    "survey": _described(STR, "path of the survey the targets were built from, or 'builtin'"),
}
"""Root attributes ``costmap-data label`` writes (evaluate and show need the camera ones), optional for older
or hand-written shards."""


def _group(datasets: dict[str, Any], attrs: dict[str, Any]) -> dict[str, Any]:
    return {
        "type": "object",
        "required": ["attrs", "datasets"],
        "properties": {"attrs": _attrs({"frames": {"type": "integer", "minimum": 0}, **attrs}), "datasets": datasets},
    }


def _document(
    name: str,
    description: str,
    attrs: dict[str, Any],
    datasets: dict[str, Any],
    groups: dict[str, Any] | None = None,
    required_groups: list[str] | None = None,
    optional_attrs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    major, minor = SCHEMAS[name]
    root_attrs = {
        "schema": {"const": name},
        "schema_version": {"type": "string", "pattern": rf"^{major}\.[0-9]+$"},
        **COMMON_ATTRS,
        **attrs,
    }
    attrs_schema = _attrs(root_attrs)
    attrs_schema["properties"].update(optional_attrs or {})
    groups_schema: dict[str, Any] = {
        "type": "object",
        "required": sorted(required_groups or []),
        "properties": groups or {},
        "additionalProperties": {"$ref": "#/$defs/any_group"},
    }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"https://costmap-data.invalid/schemas/{SCHEMA_FILES[name]}",
        "title": f"{name} {major}.{minor}",
        "description": description,
        "type": "object",
        "required": ["attrs", "datasets", "groups"],
        "properties": {"attrs": attrs_schema, "datasets": datasets, "groups": groups_schema},
        "$defs": {
            "dataset_attrs": {
                "type": "object",
                "required": ["nbytes"],
                "anyOf": [{"required": ["blake3"]}, {"required": ["sha256"]}],
                "properties": {
                    "blake3": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
                    "sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
                    "nbytes": {"type": "integer", "minimum": 0},
                },
            },
            "any_dataset": {
                "type": "object",
                "required": ["dtype", "shape", "attrs"],
                "properties": {
                    "dtype": STR,
                    "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}, "minItems": 1},
                    "attrs": {"$ref": "#/$defs/dataset_attrs"},
                },
            },
            "any_group": {
                "type": "object",
                "required": ["attrs", "datasets"],
                "properties": {
                    "attrs": {"type": "object", "required": ["frames"]},
                    "datasets": {"type": "object", "additionalProperties": {"$ref": "#/$defs/any_dataset"}},
                },
            },
        },
    }


def documents() -> dict[str, dict[str, Any]]:
    """Schema name -> JSON Schema document."""
    series_groups = {
        g: _group(_datasets(req, opt), {**SOURCE_ATTRS, **extra}) for g, (req, opt, extra) in SERIES_GROUPS.items()
    }
    synced = _datasets(SYNCED_DATASETS)
    synced["properties"]["reason"] = _reason_dataset()
    return {
        RAW_FRAMES: _document(
            RAW_FRAMES,
            "Camera frames of one run, sorted by stamp_ns, as numbered shards frames-NNNNN.h5 (first axis = frame).",
            {**SET_ATTRS, **SOURCE_ATTRS},
            _datasets(RAW_FRAMES_DATASETS),
        ),
        RAW_SERIES: _document(
            RAW_SERIES,
            "Sensor time series of one run (series.h5): one group per sensor, each with stamp_ns first.",
            {},
            _datasets({}),
            series_groups,
        ),
        SYNCED: _document(
            SYNCED,
            "One pose per camera frame (poses.h5), map <- base_link, with sync quality and usability flags.",
            {"camera_offset_ns": INTEGER, "odom_to_map_rms_m": NUMBER},
            synced,
        ),
        LABELED: _document(
            LABELED,
            "Training frames of one run (shard-NNNNN.h5): top-down and image-plane targets (float16), their score"
            " and known masks (bit-packed rows, dataset attribute width), per-frame homographies and pose; the image"
            " is the raw shards' frame frame_index (raw_frames, raw_set_id), or a copy in 'image'.",
            {**SET_ATTRS, **LABELED_ATTRS},
            _datasets(LABELED_DATASETS, LABELED_OPTIONAL_DATASETS),
            optional_attrs=LABELED_OPTIONAL_ATTRS,
        ),
        TRUTH_SCHEMA: _document(
            TRUTH_SCHEMA,
            "Synthetic ground truth of one run (truth/<run>.h5): vehicle state at every camera stamp and at 200 Hz.",
            {"camera_offset_ns": INTEGER, "seed": INTEGER},
            _datasets({}),
            {g: _group(_datasets(TRUTH_GROUP), {}) for g in ("camera", "imu")},
            ["camera", "imu"],
        ),
    }


def _reason_dataset() -> dict[str, Any]:
    base = _dataset(["uint8"], ())
    base["properties"]["attrs"] = {
        "allOf": [{"$ref": "#/$defs/dataset_attrs"}, {"type": "object", "required": ["reason_codes"],
                                                       "properties": {"reason_codes": STR}}],
    }  # fmt: skip
    return base


def render(doc: dict[str, Any]) -> str:
    """Canonical text of a schema file."""
    return json.dumps(doc, indent=2, sort_keys=False) + "\n"


def main() -> None:
    """Write every schema into the package folder and the top-level ``schemas/`` copy."""
    pkg = Path(__file__).resolve().parents[1] / "schemas"
    top = Path(__file__).resolve().parents[2] / "schemas"
    for folder in (pkg, top):
        folder.mkdir(parents=True, exist_ok=True)
        for name, doc in documents().items():
            (folder / SCHEMA_FILES[name]).write_text(render(doc), encoding="utf-8")


if __name__ == "__main__":
    main()
