"""The self-model's network: its settings, its weights as numpy arrays, and its ONNX graph (no torch here).

One small convolutional network per arm reads that arm's focused image half
(R x R, uint8 RGB) and gives a ``embed``-wide embedding and the arm's 5
joints. ``depth`` 3x3 convolutions of stride 2 (channels ``width`` x 1, 2, 4,
4, 4, ...), each normalised (``batch`` norm, folded into the convolution when
exported, or ``group`` norm) and followed by ReLU; the feature map is pooled
(``avg``: global average) or flattened (``flatten``); a linear layer to the
embedding (ReLU) and a linear head to the 5 joints, each divided by its range
(so the head learns numbers in [-1, 1]). The graph takes uint8 images (N, R,
R, 3) and gives ``embedding`` (N, embed) and ``joints`` (N, 5) in degrees (the
scaling is inside the graph, as the VAE's graphs do).

:class:`NetWeights` holds one arm's weights, written by
:mod:`~mirror_imitation.perception.selftrain` (torch) or drawn here from a
seed (an untrained network: the registry's control, like ``random-vit``), and
:func:`onnx_model` builds the graph of them by hand, so exporting needs no
torch and the same weights always give the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.knobs import check_knobs, knob

ARM_DOF = 5
"""The joints of one arm (the head's outputs); the last, wrist_prosup, never moves."""
ARM_MOVING = 4
"""The joints of one arm that babbling moves (the loss and the score read only these)."""
ARM_LO = PAPER_RANGES_DEG[:ARM_DOF, 0].astype(np.float32)
ARM_SPAN = (PAPER_RANGES_DEG[:ARM_DOF, 1] - PAPER_RANGES_DEG[:ARM_DOF, 0]).astype(np.float32)
NORMS = ("batch", "group")
POOLS = ("avg", "flatten")
LOSSES = ("smooth_l1", "l1", "mse")
GROUPS = 4
"""Channels per group of ``group`` norm (a layer of C channels has C / 4 groups, at least 1)."""
BN_EPS = 1e-5


def scaled_joints(degrees: np.ndarray) -> np.ndarray:
    """One arm's joints (N, 5) in degrees as the head learns them: (angle - low) / range * 2 - 1, in [-1, 1]."""
    return ((np.asarray(degrees, dtype=np.float32) - ARM_LO) / ARM_SPAN * 2.0 - 1.0).astype(np.float32)


@dataclass(frozen=True)
class NetSettings:
    """The self-model's network and its training (every field a knob; each joined after configs were hashed)."""

    width: int = field(
        default=16,
        metadata=knob(
            "--self-width",
            name="self_width",
            help="self-model: channels of its first layer (then x2, x4, x4...)",
            minimum=1,
            maximum=256,
            later=True,
        ),
    )
    depth: int = field(
        default=4,
        metadata=knob(
            "--self-depth",
            name="self_depth",
            help="self-model: 3x3 stride-2 convolution layers",
            minimum=1,
            maximum=6,
            later=True,
        ),
    )
    embed: int = field(
        default=64,
        metadata=knob(
            "--self-embed",
            name="self_embed",
            help="self-model: width of its embedding (a key per arm)",
            minimum=1,
            maximum=1024,
            later=True,
        ),
    )
    norm: str = field(
        default="batch",
        metadata=knob(
            "--self-norm",
            name="self_norm",
            help="self-model: normalisation after each convolution",
            choices=NORMS,
            later=True,
        ),
    )
    pool: str = field(
        default="flatten",
        metadata=knob(
            "--self-pool",
            name="self_pool",
            help="self-model: the last feature map flattened or averaged",
            choices=POOLS,
            later=True,
        ),
    )
    epochs: int = field(
        default=30,
        metadata=knob(
            "--self-epochs",
            name="self_epochs",
            help="self-model: training epochs",
            minimum=1,
            maximum=10_000,
            later=True,
        ),
    )
    batch_size: int = field(
        default=64,
        metadata=knob(
            "--self-batch",
            name="self_batch",
            help="self-model: images per training batch",
            minimum=1,
            maximum=65_536,
            later=True,
        ),
    )
    lr: float = field(
        default=3e-3,
        metadata=knob(
            "--self-lr",
            name="self_lr",
            help="self-model: the one-cycle schedule's peak learning rate (AdamW)",
            positive=True,
            maximum=10.0,
            later=True,
        ),
    )
    weight_decay: float = field(
        default=1e-4,
        metadata=knob(
            "--self-weight-decay",
            name="self_weight_decay",
            help="self-model: AdamW weight decay",
            maximum=10.0,
            later=True,
        ),
    )
    loss: str = field(
        default="smooth_l1",
        metadata=knob(
            "--self-loss",
            name="self_loss",
            help="self-model: loss on the joints over their ranges",
            choices=LOSSES,
            later=True,
        ),
    )
    train_seed: int = field(
        default=0,
        metadata=knob(
            "--self-train-seed", name="self_train_seed", help="self-model: training seed", minimum=0, later=True
        ),
    )
    holdout: float = field(
        default=0.2,
        metadata=knob(
            "--self-holdout",
            name="self_holdout",
            help="self-model: the last fraction of babbling movements held out (whole movements) as validation",
            maximum=0.9,
            later=True,
        ),
    )
    augment: str = field(
        default="none",
        metadata=knob(
            "--self-augment",
            name="self_augment",
            help="self-model: augmentation of training batches, e.g. shift=3,scale=0.1,light=0.2,bg=0.5,mask=1 (none: off)",
            metavar="SPEC",
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "selfmodel")
        from mirror_imitation.perception.selfaugment import canonical_augment

        object.__setattr__(self, "augment", canonical_augment(self.augment))

    def net_dict(self) -> dict[str, Any]:
        """Every network and training setting, for the model's cache name."""
        return {f.name: getattr(self, f.name) for f in fields(NetSettings)}

    def channels(self) -> list[int]:
        """The channels of each convolution layer: width x 1, 2, 4, 4, ..."""
        return [self.width * min(2**i, 4) for i in range(self.depth)]

    def check_resolution(self, resolution: int) -> None:
        """Refuse a resolution the layers cannot halve ``depth`` times."""
        if resolution < 2**self.depth:
            raise ValueError(
                f"the self-model's {self.depth} stride-2 layers need images of at least {2**self.depth} px, "
                f"got a resolution of {resolution}; raise the resolution or lower --self-depth"
            )


def feature_side(resolution: int, depth: int) -> int:
    """The side of the last feature map: ``resolution`` halved (rounding up) ``depth`` times (3x3, pad 1, stride 2)."""
    side = resolution
    for _ in range(depth):
        side = (side + 1) // 2
    return side


@dataclass
class NetWeights:
    """One arm's network as numpy arrays, in inference form.

    ``convs``: per layer (W (out, in, 3, 3), b (out,)) with batch norm folded in;
    ``norms``: per layer (gamma, beta) of group norm, or ``None`` (batch norm, folded);
    ``embed`` and ``head``: (W (out, in), b (out,)) of the two linear layers.
    """

    settings: NetSettings
    resolution: int
    convs: list[tuple[np.ndarray, np.ndarray]]
    norms: list[tuple[np.ndarray, np.ndarray] | None]
    embed: tuple[np.ndarray, np.ndarray]
    head: tuple[np.ndarray, np.ndarray]


def random_weights(settings: NetSettings, resolution: int, seed: int = 0) -> NetWeights:
    """An untrained network drawn from ``seed`` (He-normal weights, zero biases): the registry's control."""
    settings.check_resolution(resolution)
    rng = np.random.default_rng(seed)
    convs, norms, cin = [], [], 3
    for cout in settings.channels():
        w = rng.normal(0.0, np.sqrt(2.0 / (cin * 9)), size=(cout, cin, 3, 3)).astype(np.float32)
        convs.append((w, np.zeros(cout, np.float32)))
        norms.append((np.ones(cout, np.float32), np.zeros(cout, np.float32)) if settings.norm == "group" else None)
        cin = cout
    flat = cin if settings.pool == "avg" else cin * feature_side(resolution, settings.depth) ** 2
    embed = (
        rng.normal(0.0, np.sqrt(2.0 / flat), size=(settings.embed, flat)).astype(np.float32),
        np.zeros(settings.embed, np.float32),
    )
    head = (
        rng.normal(0.0, np.sqrt(1.0 / settings.embed), size=(ARM_DOF, settings.embed)).astype(np.float32),
        np.zeros(ARM_DOF, np.float32),
    )
    return NetWeights(settings, resolution, convs, norms, embed, head)


def onnx_model(weights: NetWeights, name: str = "selfmodel_arm") -> Any:
    """The ONNX graph of one arm's network: uint8 images (N, R, R, 3) -> ``embedding`` (N, E), ``joints`` (N, 5) degrees."""
    from onnx import TensorProto, checker, helper, numpy_helper

    inits: list[Any] = []
    nodes: list[Any] = []

    def const(key: str, value: np.ndarray) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value), key))
        return key

    nodes.append(helper.make_node("Cast", ["images"], ["x_f"], to=TensorProto.FLOAT))
    nodes.append(helper.make_node("Transpose", ["x_f"], ["x_t"], perm=[0, 3, 1, 2]))
    nodes.append(helper.make_node("Mul", ["x_t", const("pixel_scale", np.array(1.0 / 255.0, np.float32))], ["x_s"]))
    nodes.append(helper.make_node("Sub", ["x_s", const("pixel_mid", np.array(0.5, np.float32))], ["x0"]))
    x = "x0"
    for i, ((w, b), norm) in enumerate(zip(weights.convs, weights.norms, strict=True)):
        conv = f"conv{i}"
        nodes.append(
            helper.make_node(
                "Conv",
                [x, const(f"{conv}.W", w), const(f"{conv}.b", b)],
                [f"{conv}.y"],
                kernel_shape=[3, 3],
                pads=[1, 1, 1, 1],
                strides=[2, 2],
            )
        )
        y = f"{conv}.y"
        if norm is not None:
            y = _group_norm(conv, y, norm, nodes, const)
        nodes.append(helper.make_node("Relu", [y], [f"{conv}.a"]))
        x = f"{conv}.a"
    if weights.settings.pool == "avg":
        nodes.append(helper.make_node("GlobalAveragePool", [x], ["pooled4"]))
        nodes.append(helper.make_node("Flatten", ["pooled4"], ["pooled"], axis=1))
    else:
        nodes.append(helper.make_node("Flatten", [x], ["pooled"], axis=1))
    we, be = weights.embed
    nodes.append(
        helper.make_node("Gemm", ["pooled", const("embed.W", we), const("embed.b", be)], ["embed_pre"], transB=1)
    )
    nodes.append(helper.make_node("Relu", ["embed_pre"], ["embedding"]))
    wh, bh = weights.head
    nodes.append(
        helper.make_node("Gemm", ["embedding", const("head.W", wh), const("head.b", bh)], ["scaled"], transB=1)
    )
    # degrees = (scaled + 1) / 2 * span + low
    nodes.append(helper.make_node("Add", ["scaled", const("one", np.array(1.0, np.float32))], ["shifted"]))
    nodes.append(helper.make_node("Mul", ["shifted", const("half_span", ARM_SPAN / 2.0)], ["spanned"]))
    nodes.append(helper.make_node("Add", ["spanned", const("low", ARM_LO)], ["joints"]))
    r = weights.resolution
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info("images", TensorProto.UINT8, ["N", r, r, 3])],
        [
            helper.make_tensor_value_info("embedding", TensorProto.FLOAT, ["N", weights.settings.embed]),
            helper.make_tensor_value_info("joints", TensorProto.FLOAT, ["N", ARM_DOF]),
        ],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="mirror-imitation")
    model.ir_version = 8
    checker.check_model(model)
    return model


def _group_norm(prefix: str, x: str, norm: tuple[np.ndarray, np.ndarray], nodes: list[Any], const: Any) -> str:
    """Group norm as ONNX 17 has it: reshape to (N, G, -1), InstanceNormalization, reshape back, scale and shift."""
    from onnx import helper

    gamma, beta = norm
    channels = len(gamma)
    groups = max(1, channels // GROUPS)
    nodes.append(helper.make_node("Shape", [x], [f"{prefix}.shape"]))
    nodes.append(
        helper.make_node(
            "Reshape", [x, const(f"{prefix}.gshape", np.array([0, groups, -1], np.int64))], [f"{prefix}.g"]
        )
    )
    nodes.append(
        helper.make_node(
            "InstanceNormalization",
            [
                f"{prefix}.g",
                const(f"{prefix}.ones", np.ones(groups, np.float32)),
                const(f"{prefix}.zeros", np.zeros(groups, np.float32)),
            ],
            [f"{prefix}.gn"],
            epsilon=BN_EPS,
        )
    )
    nodes.append(helper.make_node("Reshape", [f"{prefix}.gn", f"{prefix}.shape"], [f"{prefix}.n"]))
    nodes.append(
        helper.make_node("Mul", [f"{prefix}.n", const(f"{prefix}.gamma", gamma.reshape(-1, 1, 1))], [f"{prefix}.ng"])
    )
    nodes.append(
        helper.make_node("Add", [f"{prefix}.ng", const(f"{prefix}.beta", beta.reshape(-1, 1, 1))], [f"{prefix}.nb"])
    )
    return f"{prefix}.nb"


def session(model_bytes: bytes, threads: int = 1) -> Any:
    """An onnxruntime session of a serialised graph, with fixed threads (as the VAE codec runs)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(model_bytes, sess_options=options, providers=["CPUExecutionProvider"])
