"""A trained network for a microcontroller: its weights as JSON, and a C header with a
plain-C forward pass (no libraries beyond <math.h>).

The header covers the networks whose inputs are the nine readings (the seed and sincos
routes, raw or calibrated); the hybrid needs the calibration and the inverse kinematics
first, which the C side would have to do itself.
"""

from __future__ import annotations

import json

from imulab.interop.calibration_exports import c_array
from imulab.learning.model_file import ModelError, NetworkModel
from imulab.rig.config import RigConfig

ACTIVATIONS_C = {
    "tanh": "tanhf(v)",
    "silu": "v / (1.0f + expf(-v))",
    "relu": "(v > 0.0f ? v : 0.0f)",
    "identity": "v",
}


def weights_json(model: NetworkModel) -> str:
    """The layers and scalings alone, as JSON (row-major weights, out × in)."""
    return (
        json.dumps(
            {
                "arch": model.arch,
                "inputs": model.inputs,
                "target": model.target,
                "input_offset": model.input_offset,
                "input_scale": model.input_scale,
                "output_offset": model.output_offset,
                "output_scale": model.output_scale,
                "layers": [layer.model_dump() for layer in model.layers],
            },
            indent=1,
        )
        + "\n"
    )


def c_header(model: NetworkModel, rig: RigConfig, name: str = "imulab_net") -> str:
    """C header: `void imulab_net(const float in[9], float out[2])`, angles in degrees,
    wrapped into each joint's range as the Python prediction does."""
    if model.target == "residual-degrees":
        raise ModelError(
            "the hybrid route needs the calibration and inverse kinematics before "
            "the network; export a seed or sincos model for the C header"
        )
    widths = [len(model.input_offset)] + [len(layer.bias) for layer in model.layers]
    lines = [
        f"/* imulab network ({model.arch}, {model.inputs} inputs, {model.target} targets).",
        " * in: acc[3] g, gyro[3] deg/s, mag[3] uT (calibrated first if the model says so);",
        " * out: q1, q2 in degrees (DH convention). */",
        "#ifndef IMULAB_NET_H",
        "#define IMULAB_NET_H",
        "#include <math.h>",
        "",
        c_array("IMULAB_IN_OFFSET", model.input_offset),
        c_array("IMULAB_IN_SCALE", model.input_scale),
        c_array("IMULAB_OUT_OFFSET", model.output_offset),
        c_array("IMULAB_OUT_SCALE", model.output_scale),
    ]
    for k, layer in enumerate(model.layers):
        lines += [c_array(f"IMULAB_W{k}", layer.weight), c_array(f"IMULAB_B{k}", layer.bias)]
    widest = max(widths)
    lines += [
        "",
        f"static inline void {name}(const float in[{widths[0]}], float out[2]) {{",
        f"  float a[{widest}], b[{widest}];",
        f"  for (int i = 0; i < {widths[0]}; ++i) a[i] = (in[i] - IMULAB_IN_OFFSET[i]) "
        "/ IMULAB_IN_SCALE[i];",
    ]
    for k, layer in enumerate(model.layers):
        src, dst = ("a", "b") if k % 2 == 0 else ("b", "a")
        lines += [
            f"  for (int i = 0; i < {widths[k + 1]}; ++i) {{",
            f"    float v = IMULAB_B{k}[i];",
            f"    for (int j = 0; j < {widths[k]}; ++j) v += IMULAB_W{k}[i][j] * {src}[j];",
            f"    {dst}[i] = {ACTIVATIONS_C[layer.activation]};",
            "  }",
        ]
    last = "b" if len(model.layers) % 2 == 1 else "a"
    lines.append(
        f"  for (int i = 0; i < {widths[-1]}; ++i) {last}[i] = {last}[i] * "
        "IMULAB_OUT_SCALE[i] + IMULAB_OUT_OFFSET[i];"
    )
    if model.target == "sincos":
        lines += [
            f"  out[0] = atan2f({last}[0], {last}[1]) * 57.29577951f;",
            f"  out[1] = atan2f({last}[2], {last}[3]) * 57.29577951f;",
        ]
        for i, joint in enumerate(rig.joints):  # into [min − 30°, min + 330°)
            low = joint.min_deg - 30.0
            lines += [
                f"  while (out[{i}] < {low:.1f}f) out[{i}] += 360.0f;",
                f"  while (out[{i}] >= {low + 360:.1f}f) out[{i}] -= 360.0f;",
            ]
    else:
        lines += [f"  out[0] = {last}[0];", f"  out[1] = {last}[1];"]
    lines += ["}", "", "#endif /* IMULAB_NET_H */", ""]
    return "\n".join(lines)
