"""PyTorch twin of vapo's affordance U-Net and loss, for speed comparison and parity checks.

The network (crates/vapo-affordance/src/unet.rs) and the loss (src/loss.rs) are rebuilt
layer for layer with the same parameter names, initialisation scheme and optimiser.

    python bench/pytorch_reference.py unet [--batch 32 --height 200 --width 200 --reps 3]
        prints {"unet_step_ms": ..., "inference_200_ms": ..., "inference_64_ms": ..., ...}
        with the timing protocol of vapo's bench_unet_step / bench_unet_inference
        (one warm-up, then the mean over --reps).
    python bench/pytorch_reference.py check CASE.safetensors
        replays a case written by `cargo run --release -p vapo-affordance --example
        pytorch_parity -- CASE.safetensors` and compares losses and outputs.

Run it with the python of the venv made by scripts/setup (torch 2.15.0, the libtorch that
vapo links), e.g. ~/.cache/vapo/torch-2.15.0/bin/python. Only torch and the standard library
are needed. --threads defaults to libtorch's default, which is also what vapo uses.
"""

import argparse
import json
import struct
import sys
import time

import torch
import torch.nn.functional as F
from torch import nn

NUM_CLASSES = 2
ENCODER_CHANNELS = (16, 32, 64, 128)
DECODER_CHANNELS = (128, 64, 32)
LOSS_WEIGHTS = dict(cross_entropy=1.0, dice=5.0, direction=2.5, background_direction=0.1)
LEARNING_RATE = 1e-3
WEIGHT_DECAY = 1e-3


class ConvBnRelu(nn.Module):
    def __init__(self, in_channels, out_channels, stride=1):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.norm = nn.BatchNorm2d(out_channels)

    def forward(self, x):
        return F.relu(self.norm(self.conv(x)))


class DoubleConv(nn.Module):
    def __init__(self, in_channels, out_channels, first_stride=1):
        super().__init__()
        self.first = ConvBnRelu(in_channels, out_channels, first_stride)
        self.second = ConvBnRelu(out_channels, out_channels)

    def forward(self, x):
        return self.second(self.first(x))


class UNet(nn.Module):
    def __init__(self, encoder_channels=ENCODER_CHANNELS, decoder_channels=DECODER_CHANNELS):
        super().__init__()
        stem, e2, e4, e8 = encoder_channels
        d4, d2, d1 = decoder_channels
        self.stem = ConvBnRelu(1, stem)
        self.down1 = DoubleConv(stem, e2, 2)
        self.down2 = DoubleConv(e2, e4, 2)
        self.down3 = DoubleConv(e4, e8, 2)
        self.up1 = DoubleConv(e8 + e4, d4)
        self.up2 = DoubleConv(d4 + e2, d2)
        self.up3 = DoubleConv(d2, d1)
        self.mask_head = nn.Conv2d(d1, NUM_CLASSES, 3, padding=1)
        self.direction_head = nn.Conv2d(d1, 2, 1, bias=False)
        # vapo's initialisation scheme (values differ: vapo draws them from ChaCha8).
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_uniform_(module.weight, mode="fan_in", nonlinearity="relu")
                if module.bias is not None:
                    nn.init.zeros_(module.bias)

    def forward(self, images):
        full = self.stem(images)
        half = self.down1(full)
        quarter = self.down2(half)
        eighth = self.down3(quarter)
        up = lambda x: F.interpolate(x, scale_factor=2.0, mode="nearest")
        decoded = self.up1(torch.cat([up(eighth), quarter], 1))
        decoded = self.up2(torch.cat([up(decoded), half], 1))
        decoded = self.up3(up(decoded))
        return self.mask_head(decoded), self.direction_head(decoded)


def dice_loss(mask_logits, labels):
    probabilities = mask_logits.softmax(1)
    one_hot = F.one_hot(labels, NUM_CLASSES).permute(0, 3, 1, 2).float()
    intersection = (probabilities * one_hot).sum((2, 3))
    total = (probabilities + one_hot).sum((2, 3))
    return 1.0 - (2.0 * intersection / (total + 1e-7)).mean()


def direction_loss(predicted, target, labels, background_weight):
    per_pixel = 0.5 * (1.0 - F.cosine_similarity(predicted, target, dim=1, eps=1e-8))
    foreground = (labels == 1).float()
    background = 1.0 - foreground

    def masked_mean(weights):
        return (per_pixel * weights).sum() / weights.sum().clamp_min(1.0)

    return masked_mean(foreground) + background_weight * masked_mean(background)


def affordance_loss(mask_logits, directions, labels, target_directions, weights=LOSS_WEIGHTS):
    cross_entropy = F.cross_entropy(mask_logits, labels)
    dice = dice_loss(mask_logits, labels)
    direction = direction_loss(directions, target_directions, labels, weights["background_direction"])
    total = (
        weights["cross_entropy"] * cross_entropy
        + weights["dice"] * dice
        + weights["direction"] * direction
    )
    return total, cross_entropy, dice, direction


def train_step(net, optimizer, images, labels, target_directions, weights=LOSS_WEIGHTS):
    mask_logits, directions = net(images)
    terms = affordance_loss(mask_logits, directions, labels, target_directions, weights)
    optimizer.zero_grad()
    terms[0].backward()
    optimizer.step()
    return [t.item() for t in terms]


def random_batch(batch, height, width):
    """vapo's benchmark batch: normal images, ~10 % foreground, random unit directions."""
    labels = (torch.rand(batch, height, width) < 0.1).long()
    angles = torch.rand(batch, 1, height, width) * 2 * torch.pi
    images = torch.randn(batch, 1, height, width)
    return images, labels, torch.cat([angles.cos(), angles.sin()], 1)


def bench_step_ms(batch, height, width, reps):
    torch.manual_seed(0)
    net = UNet().train()
    optimizer = torch.optim.Adam(net.parameters(), lr=LEARNING_RATE, weight_decay=WEIGHT_DECAY)
    inputs = random_batch(batch, height, width)
    train_step(net, optimizer, *inputs)
    start = time.perf_counter()
    for _ in range(reps):
        train_step(net, optimizer, *inputs)
    return (time.perf_counter() - start) * 1e3 / reps


def bench_inference_ms(height, width, reps):
    torch.manual_seed(0)
    net = UNet().eval()
    image = torch.randn(1, 1, height, width)
    with torch.no_grad():
        def run():
            mask_logits, directions = net(image)
            return mask_logits.sum().item() + directions.sum().item()

        run()
        start = time.perf_counter()
        for _ in range(reps):
            run()
        return (time.perf_counter() - start) * 1e3 / reps


def read_safetensors(path):
    """Minimal reader of the safetensors layout (8-byte header length, JSON header, data)."""
    dtypes = {"F32": torch.float32, "F64": torch.float64, "I64": torch.int64}
    with open(path, "rb") as file:
        data = file.read()
    (header_length,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + header_length])
    body = memoryview(data)[8 + header_length :]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        start, end = info["data_offsets"]
        flat = torch.frombuffer(bytearray(body[start:end]), dtype=dtypes[info["dtype"]])
        tensors[name] = flat.reshape(info["shape"])
    return tensors


def check(path):
    tensors = read_safetensors(path)
    case = {k[len("case.") :]: v for k, v in tensors.items() if k.startswith("case.")}
    weights = {k: v for k, v in tensors.items() if not k.startswith("case.")}
    encoder = tuple(weights[f"{name}.first.conv.weight"].shape[0] for name in ("down1", "down2", "down3"))
    decoder = tuple(weights[f"{name}.first.conv.weight"].shape[0] for name in ("up1", "up2", "up3"))
    net = UNet((weights["stem.conv.weight"].shape[0],) + encoder, decoder)
    missing, unexpected = net.load_state_dict(weights, strict=False)
    missing = [name for name in missing if not name.endswith("num_batches_tracked")]
    if missing or unexpected:
        sys.exit(f"parameter names differ: missing {missing}, unexpected {unexpected}")
    learning_rate, weight_decay, ce, dice, direction, background = case["hyper"].tolist()
    loss_weights = dict(cross_entropy=ce, dice=dice, direction=direction, background_direction=background)
    optimizer = torch.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    net.train()
    losses = torch.tensor(
        [
            train_step(net, optimizer, case["images"], case["labels"], case["directions"], loss_weights)
            for _ in range(case["losses"].shape[0])
        ],
        dtype=torch.float64,
    )
    net.eval()
    with torch.no_grad():
        mask_logits, directions = net(case["images"])
    report = {
        "loss_max_rel_diff": ((losses - case["losses"]).abs() / case["losses"].abs()).max().item(),
        "eval_mask_logits_max_abs_diff": (mask_logits - case["eval_mask_logits"]).abs().max().item(),
        "eval_directions_max_abs_diff": (directions - case["eval_directions"]).abs().max().item(),
        "vapo_losses": case["losses"].tolist(),
        "pytorch_losses": losses.tolist(),
    }
    print(json.dumps(report))
    ok = (
        report["loss_max_rel_diff"] < 1e-4
        and report["eval_mask_logits_max_abs_diff"] < 1e-3
        and report["eval_directions_max_abs_diff"] < 1e-3
    )
    sys.exit(0 if ok else "PyTorch and vapo disagree")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    unet = commands.add_parser("unet", help="time a training step and inference")
    unet.add_argument("--batch", type=int, default=32)
    unet.add_argument("--height", type=int, default=200)
    unet.add_argument("--width", type=int, default=200)
    unet.add_argument("--reps", type=int, default=3)
    unet.add_argument("--inference-reps", type=int, default=20)
    unet.add_argument("--threads", type=int, default=torch.get_num_threads())
    parity = commands.add_parser("check", help="replay a vapo parity case")
    parity.add_argument("case")
    args = parser.parse_args()
    if args.command == "check":
        check(args.case)
        return
    torch.set_num_threads(args.threads)
    result = {
        "unet_step_ms": bench_step_ms(args.batch, args.height, args.width, args.reps),
        "inference_200_ms": bench_inference_ms(200, 200, args.inference_reps),
        "inference_64_ms": bench_inference_ms(64, 64, args.inference_reps),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "batch": args.batch,
        "height": args.height,
        "width": args.width,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
