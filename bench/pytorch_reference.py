"""PyTorch twins of vapo's affordance U-Net and loss and of its SAC update, for speed comparison
and parity checks.

The network (crates/vapo-affordance/src/unet.rs) and the loss (src/loss.rs) are rebuilt
layer for layer with the same parameter names, initialisation scheme and optimiser.

    python bench/pytorch_reference.py unet [--batch 32 --height 200 --width 200 --reps 3]
        prints {"unet_step_ms": ..., "inference_200_ms": ..., "inference_64_ms": ..., ...}
        with the timing protocol of vapo's bench_unet_step / bench_unet_inference
        (one warm-up, then the mean over --reps).
    python bench/pytorch_reference.py sac [--batch 256 --cpu-batch 128 --reps 3 --fused]
        prints {"sac_update_ms", "sac_update_ms_cpu", "act_ms"} as `vapo bench nn`: one full SAC
        update (critics, actor, temperature, Polyak) of crates/vapo-agent's networks with 5 x 64
        x 64 images and a 7-value state, in the paper's layout (separate encoders, batch 256) and
        the CPU layout (one critic-owned encoder, batch 128), and one deterministic action.
    python bench/pytorch_reference.py check CASE.safetensors
        replays a case written by `cargo run --release -p vapo-affordance --example
        pytorch_parity -- CASE.safetensors` and compares losses and outputs.

Run it with the python of the venv made by scripts/setup (torch 2.15.0, the libtorch that
vapo links), e.g. ~/.cache/vapo/torch-2.15.0/bin/python. Only torch and the standard library
are needed. --threads defaults to 1, as `vapo bench nn` (one thread is fastest on this
machine's single shared core; see docs/affordance.md).
"""

import argparse
import json
import math
import struct
import sys
import time

import torch
import torch.nn.functional as F
from torch import nn

NUM_CLASSES = 2
ENCODER_CHANNELS = (8, 16, 32, 64)
DECODER_CHANNELS = (16, 16, 8)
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


# ----------------------------------------------------------------------------------------------
# SAC (crates/vapo-agent/src/nets.rs and sac.rs), the same networks and update step for step.

SAC_OBS_CHANNELS, SAC_STATE, SAC_CONTINUOUS = 5, 7, 4
GRIPPER_VALUES = (1.0, -1.0)  # open, close as the critic sees them


class Encoder(nn.Module):
    def __init__(self, channels, latent=16):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, 16, 8, stride=4)
        self.conv2 = nn.Conv2d(16, 32, 4, stride=2)
        self.conv3 = nn.Conv2d(32, 64, 3, stride=1)
        self.fc = nn.Linear(128, latent)
        line = torch.linspace(-1, 1, 4)
        rows, columns = line.view(4, 1).expand(4, 4), line.view(1, 4).expand(4, 4)
        self.register_buffer("coordinates", torch.stack([columns.flatten(), rows.flatten()], 1))

    def forward(self, images):
        maps = F.relu(self.conv3(F.relu(self.conv2(F.relu(self.conv1(images))))))
        attention = maps.flatten(2).softmax(-1)
        return self.fc((attention @ self.coordinates).flatten(1))


class DenseTrunk(nn.Module):
    def __init__(self, in_dim, hidden=256, layers=4):
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(in_dim + k * hidden, hidden) for k in range(layers))
        self.out_dim = in_dim + layers * hidden

    def forward(self, x):
        for layer in self.layers:
            x = torch.cat([F.silu(layer(x)), x], 1)
        return x


def features(encoder, images, state):
    return torch.cat([encoder(images), state], 1) if encoder is not None else state


class Actor(nn.Module):
    def __init__(self, encoder, feature_dim):
        super().__init__()
        self.encoder = encoder
        self.trunk = DenseTrunk(feature_dim)
        self.mean = nn.Linear(self.trunk.out_dim, SAC_CONTINUOUS)
        self.log_std = nn.Linear(self.trunk.out_dim, SAC_CONTINUOUS)
        self.gripper = nn.Linear(self.trunk.out_dim, 2)

    def heads(self, f):
        h = self.trunk(f)
        return self.mean(h), self.log_std(h).clamp(-20, 2), self.gripper(h).log_softmax(-1)


class QNet(nn.Module):
    def __init__(self, in_dim):
        super().__init__()
        self.trunk = DenseTrunk(in_dim)
        self.out = nn.Linear(self.trunk.out_dim, 1)

    def forward(self, f, action):
        return self.out(self.trunk(torch.cat([f, action], 1)))


class TwinCritic(nn.Module):
    def __init__(self, encoders, in_dim):
        super().__init__()
        self.encoders = nn.ModuleList(encoders)
        self.q1, self.q2 = QNet(in_dim), QNet(in_dim)

    def features(self, images, state):
        if len(self.encoders) == 2:
            return [features(e, images, state) for e in self.encoders]
        f = features(self.encoders[0], images, state)
        return [f, f]

    def q_values(self, f, action):
        return self.q1(f[0], action), self.q2(f[1], action)


class Sac:
    def __init__(self, separate, fused=False):
        feature_dim = 16 + SAC_STATE
        critic_in = feature_dim + SAC_CONTINUOUS + 1
        enc = lambda: Encoder(SAC_OBS_CHANNELS)
        self.actor = Actor(enc() if separate else None, feature_dim)
        self.critic = TwinCritic([enc(), enc()] if separate else [enc()], critic_in)
        if separate:
            self.target = TwinCritic([enc(), enc()], critic_in)
            self.target.load_state_dict(self.critic.state_dict())
        else:
            self.target = TwinCritic([], critic_in)
            self.target.q1.load_state_dict(self.critic.q1.state_dict())
            self.target.q2.load_state_dict(self.critic.q2.state_dict())
        self.target.requires_grad_(False)
        self.log_alpha = torch.tensor([math.log(0.01)], requires_grad=True)
        adam = lambda params: torch.optim.Adam(params, lr=3e-4, fused=fused or None)
        self.actor_opt = adam(self.actor.parameters())
        self.critic_opt = adam(self.critic.parameters())
        self.alpha_opt = adam([self.log_alpha])
        self.target_entropy = -(SAC_CONTINUOUS + 1.0)

    def actor_features(self, images, state, critic_features):
        if self.actor.encoder is not None:
            return features(self.actor.encoder, images, state)
        return critic_features[0].detach()

    @staticmethod
    def sample(heads):
        mean, log_std, gripper = heads
        noise = torch.randn_like(mean)
        action = (mean + log_std.exp() * noise).tanh()
        gaussian = -0.5 * noise.square() - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = (gaussian - (1 - action.square() + 1e-6).log()).sum(1, keepdim=True)
        return action, log_prob, gripper

    @staticmethod
    def min_q(critic, f, sample):
        action = sample[0]
        qs = []
        for value in GRIPPER_VALUES:
            q1, q2 = critic.q_values(f, torch.cat([action, torch.ones_like(action[:, :1]) * value], 1))
            qs.append(torch.minimum(q1, q2))
        return torch.cat(qs, 1)

    @staticmethod
    def soft_value(min_q, sample, alpha):
        _, log_prob, gripper = sample
        return (gripper.exp() * (min_q - alpha * (log_prob + gripper))).sum(1, keepdim=True)

    def update(self, obs, action, reward, next_obs, terminated, gamma=0.99, tau=0.005):
        alpha = self.log_alpha.exp().detach()
        f = self.critic.features(*obs)
        with torch.no_grad():
            online_next = None if len(self.target.encoders) else self.critic.features(*next_obs)
            nxt = self.sample(self.actor.heads(self.actor_features(*next_obs, online_next)))
            target_f = online_next if online_next is not None else self.target.features(*next_obs)
            y = reward + (1 - terminated) * gamma * self.soft_value(self.min_q(self.target, target_f, nxt), nxt, alpha)
        q1, q2 = self.critic.q_values(f, action)
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        self.critic.requires_grad_(False)
        if self.actor.encoder is not None:
            with torch.no_grad():
                critic_f = self.critic.features(*obs)
        else:
            critic_f = [f[0].detach(), f[1].detach()]
        sample = self.sample(self.actor.heads(self.actor_features(*obs, f)))
        actor_loss = -self.soft_value(self.min_q(self.critic, critic_f, sample), sample, alpha).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        _, log_prob, gripper = sample
        expected = (log_prob + (gripper.exp() * gripper).sum(1, keepdim=True)).detach()
        alpha_loss = -(self.log_alpha * (expected + self.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            online = dict(self.critic.named_parameters())
            for name, value in self.target.named_parameters():
                value.lerp_(online[name], tau)
        return critic_loss.item(), actor_loss.item()

    def act(self, images, state):
        with torch.no_grad():
            critic_f = None if self.actor.encoder is not None else self.critic.features(images, state)
            mean, _, gripper = self.actor.heads(self.actor_features(images, state, critic_f))
            return mean.tanh().tolist(), int(gripper.argmax(-1))


def sac_batch(batch):
    """Random u8 images scaled to [-1, 1] as vapo's replay gives them, random state and actions."""
    obs = lambda: ((torch.randint(0, 256, (batch, SAC_OBS_CHANNELS, 64, 64), dtype=torch.uint8).float() / 127.5 - 1),
                   torch.rand(batch, SAC_STATE) * 2 - 1)
    gripper = torch.randint(0, 2, (batch, 1)).float() * -2 + 1
    action = torch.cat([torch.rand(batch, SAC_CONTINUOUS) * 2 - 1, gripper], 1)
    return obs(), action, torch.rand(batch, 1), obs(), (torch.rand(batch, 1) < 0.02).float()


def bench_sac_ms(separate, batch, reps, fused=False):
    """vapo's bench_update protocol: one warm-up, then the mean over reps (batch creation excluded)."""
    torch.manual_seed(0)
    agent = Sac(separate, fused)
    total = 0.0
    for rep in range(reps + 1):
        inputs = sac_batch(batch)
        start = time.perf_counter()
        agent.update(*inputs)
        if rep:
            total += time.perf_counter() - start
    images, state = sac_batch(1)[0]
    agent.act(images, state)
    start = time.perf_counter()
    for _ in range(10 * reps):
        agent.act(images, state)
    return total * 1e3 / reps, (time.perf_counter() - start) * 1e3 / (10 * reps)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    unet = commands.add_parser("unet", help="time a training step and inference")
    unet.add_argument("--batch", type=int, default=32)
    unet.add_argument("--height", type=int, default=200)
    unet.add_argument("--width", type=int, default=200)
    unet.add_argument("--reps", type=int, default=3)
    unet.add_argument("--inference-reps", type=int, default=20)
    unet.add_argument("--threads", type=int, default=1)
    sac = commands.add_parser("sac", help="time SAC updates (paper and CPU layouts) and one action")
    sac.add_argument("--batch", type=int, default=256, help="batch of the paper's layout")
    sac.add_argument("--cpu-batch", type=int, default=128, help="batch of the CPU layout")
    sac.add_argument("--reps", type=int, default=3)
    sac.add_argument("--threads", type=int, default=1)
    sac.add_argument("--fused", action="store_true", help="torch.optim.Adam(fused=True)")
    parity = commands.add_parser("check", help="replay a vapo parity case")
    parity.add_argument("case")
    args = parser.parse_args()
    if args.command == "check":
        check(args.case)
        return
    torch.set_num_threads(args.threads)
    if args.command == "sac":
        paper_ms, act_ms = bench_sac_ms(True, args.batch, args.reps, args.fused)
        cpu_ms, _ = bench_sac_ms(False, args.cpu_batch, args.reps, args.fused)
        print(json.dumps({"sac_update_ms": paper_ms, "sac_update_ms_cpu": cpu_ms, "act_ms": act_ms,
                          "threads": torch.get_num_threads(), "torch": torch.__version__, "fused_adam": args.fused}))
        return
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
