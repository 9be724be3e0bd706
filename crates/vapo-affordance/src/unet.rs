//! The affordance U-Net: a small encoder trained from scratch and the authors' decoder.
//!
//! Layout (strides relative to the input, `e` = encoder channels, `d` = decoder channels):
//!
//! ```text
//! input 1ch ─ stem conv (e0, /1) ─ down1 (e1, /2) ─ down2 (e2, /4) ─ down3 (e3, /8)
//!                                        │               │                 │
//!                                        │               └───── concat ── up1 (d0, /4)
//!                                        └──────────────────── concat ── up2 (d1, /2)
//!                                                                        up3 (d2, /1)
//!                                                      mask head (2) ┘   └ direction head (2)
//! ```
//!
//! The decoder mirrors the authors' `segmentation_models_pytorch.Unet` with encoder depth 3
//! and decoder channels (128, 64, 32): every block upsamples x2 (nearest), concatenates the
//! encoder feature of that stride (the last block has none), then applies conv3x3-BN-ReLU
//! twice. The mask head is a 3x3 conv to 2 logits with bias (smp's segmentation head), the
//! direction head a 1x1 conv to 2 channels without bias (the authors' centre head). Input
//! sides must be divisible by 8.
//!
//! The authors used a frozen ImageNet resnet18 encoder. No pretrained weights exist offline,
//! so the encoder here trains from scratch and is deliberately narrow: a full-resolution stem
//! conv then three stages of (stride-2 conv3x3, conv3x3), each conv followed by BN-ReLU, with
//! channels 16-32-64-128 by default. It needs 0.42 GMAC at 200x200 against 0.68 for the
//! resnet18 stages it replaces and has 0.29 M parameters instead of 0.68 M, which suits a few
//! thousand grayscale frames and one CPU core; the decoder (3.3 GMAC at 200x200) dominates the
//! cost either way. Its receptive field at the output is
//! about 73 px, several times the 14 px static and 10 px gripper label radii, so every pixel
//! of a labelled disc sees the disc's centre.
//!
//! Convolutions that feed a batch norm have no bias (the norm's shift replaces it).

use tch::nn;
use tch::Tensor;

/// Number of mask classes: background (0) and affordance (1).
pub const NUM_CLASSES: i64 = 2;

/// The raw network outputs, both at input resolution.
#[derive(Debug)]
pub struct UNetOutput {
    /// Class logits `[B, 2, H, W]` (softmax over dim 1 gives the class probabilities).
    pub mask_logits: Tensor,
    /// Unnormalised direction field `[B, 2, H, W]`, channel 0 = row, channel 1 = col.
    pub directions: Tensor,
}

/// conv3x3 (no bias) -> batch norm -> ReLU.
#[derive(Debug)]
struct ConvBnRelu {
    conv: nn::Conv2D,
    norm: nn::BatchNorm,
}

impl ConvBnRelu {
    fn new(path: nn::Path, in_channels: i64, out_channels: i64, stride: i64) -> Self {
        let conv_config = nn::ConvConfig {
            stride,
            padding: 1,
            bias: false,
            ..Default::default()
        };
        // PyTorch initialises the norm's scale to 1; tch's default is uniform in [0, 1].
        let norm_config = nn::BatchNormConfig {
            ws_init: nn::Init::Const(1.0),
            ..Default::default()
        };
        Self {
            conv: nn::conv2d(&path / "conv", in_channels, out_channels, 3, conv_config),
            norm: nn::batch_norm2d(&path / "norm", out_channels, norm_config),
        }
    }

    fn forward_t(&self, input: &Tensor, train: bool) -> Tensor {
        input.apply(&self.conv).apply_t(&self.norm, train).relu()
    }
}

/// Two [`ConvBnRelu`]; the first may downsample. Encoder stages and decoder blocks both use it.
#[derive(Debug)]
struct DoubleConv {
    first: ConvBnRelu,
    second: ConvBnRelu,
}

impl DoubleConv {
    fn new(path: nn::Path, in_channels: i64, out_channels: i64, first_stride: i64) -> Self {
        Self {
            first: ConvBnRelu::new(&path / "first", in_channels, out_channels, first_stride),
            second: ConvBnRelu::new(&path / "second", out_channels, out_channels, 1),
        }
    }

    fn forward_t(&self, input: &Tensor, train: bool) -> Tensor {
        self.second
            .forward_t(&self.first.forward_t(input, train), train)
    }
}

/// Decoder block: nearest x2 upsampling, concatenation with an optional skip, [`DoubleConv`].
#[derive(Debug)]
struct UpBlock {
    convs: DoubleConv,
}

impl UpBlock {
    fn forward_t(&self, input: &Tensor, skip: Option<&Tensor>, train: bool) -> Tensor {
        let (height, width) = (input.size()[2], input.size()[3]);
        let upsampled = input.upsample_nearest2d([2 * height, 2 * width], 2.0, 2.0);
        let joined = match skip {
            Some(skip) => Tensor::cat(&[&upsampled, skip], 1),
            None => upsampled,
        };
        self.convs.forward_t(&joined, train)
    }
}

/// The affordance U-Net. Variables live under the given var-store path.
#[derive(Debug)]
pub struct UNet {
    stem: ConvBnRelu,
    down: [DoubleConv; 3],
    up: [UpBlock; 3],
    mask_head: nn::Conv2D,
    direction_head: nn::Conv2D,
}

impl UNet {
    /// `encoder_channels` = (stem, stride 2, stride 4, stride 8);
    /// `decoder_channels` = (stride 4, stride 2, stride 1) block outputs.
    pub fn new(path: &nn::Path, encoder_channels: [i64; 4], decoder_channels: [i64; 3]) -> Self {
        let [stem, e2, e4, e8] = encoder_channels;
        let [d4, d2, d1] = decoder_channels;
        let up_block = |name: &str, in_channels: i64, out_channels: i64| UpBlock {
            convs: DoubleConv::new(path / name, in_channels, out_channels, 1),
        };
        Self {
            stem: ConvBnRelu::new(path / "stem", 1, stem, 1),
            down: [
                DoubleConv::new(path / "down1", stem, e2, 2),
                DoubleConv::new(path / "down2", e2, e4, 2),
                DoubleConv::new(path / "down3", e4, e8, 2),
            ],
            up: [
                up_block("up1", e8 + e4, d4),
                up_block("up2", d4 + e2, d2),
                up_block("up3", d2, d1),
            ],
            mask_head: nn::conv2d(
                path / "mask_head",
                d1,
                NUM_CLASSES,
                3,
                nn::ConvConfig {
                    padding: 1,
                    ..Default::default()
                },
            ),
            direction_head: nn::conv2d(path / "direction_head", d1, 2, 1, nn::no_bias()),
        }
    }

    /// `images`: `[B, 1, H, W]` normalised grayscale with H and W divisible by 8.
    pub fn forward_t(&self, images: &Tensor, train: bool) -> UNetOutput {
        let full = self.stem.forward_t(images, train);
        let half = self.down[0].forward_t(&full, train);
        let quarter = self.down[1].forward_t(&half, train);
        let eighth = self.down[2].forward_t(&quarter, train);
        let decoded = self.up[0].forward_t(&eighth, Some(&quarter), train);
        let decoded = self.up[1].forward_t(&decoded, Some(&half), train);
        let decoded = self.up[2].forward_t(&decoded, None, train);
        UNetOutput {
            mask_logits: decoded.apply(&self.mask_head),
            directions: decoded.apply(&self.direction_head),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn output_shapes(
        height: i64,
        width: i64,
        encoder: [i64; 4],
        decoder: [i64; 3],
    ) -> [Vec<i64>; 2] {
        let var_store = nn::VarStore::new(Device::Cpu);
        let net = UNet::new(&var_store.root(), encoder, decoder);
        let images = Tensor::randn([3, 1, height, width], (Kind::Float, Device::Cpu));
        let output = net.forward_t(&images, true);
        [output.mask_logits.size(), output.directions.size()]
    }

    #[test]
    fn outputs_have_input_resolution_with_two_mask_and_two_direction_channels() {
        let expected = vec![3, 2, 32, 48];
        assert_eq!(
            output_shapes(32, 48, [4, 8, 8, 16], [16, 8, 8]),
            [expected.clone(), expected]
        );
        let expected = vec![3, 2, 64, 64];
        assert_eq!(
            output_shapes(64, 64, [16, 32, 64, 128], [128, 64, 32]),
            [expected.clone(), expected]
        );
    }

    #[test]
    fn variables_follow_the_documented_layout() {
        let var_store = nn::VarStore::new(Device::Cpu);
        UNet::new(&var_store.root(), [16, 32, 64, 128], [128, 64, 32]);
        let variables = var_store.variables();
        let shape = |name: &str| variables[name].size();
        assert_eq!(shape("stem.conv.weight"), [16, 1, 3, 3]);
        assert_eq!(shape("down3.first.conv.weight"), [128, 64, 3, 3]);
        assert_eq!(shape("up1.first.conv.weight"), [128, 128 + 64, 3, 3]);
        assert_eq!(shape("up2.first.conv.weight"), [64, 128 + 32, 3, 3]);
        assert_eq!(shape("up3.first.conv.weight"), [32, 64, 3, 3]);
        assert_eq!(shape("mask_head.weight"), [2, 32, 3, 3]);
        assert_eq!(shape("mask_head.bias"), [2]);
        assert_eq!(shape("direction_head.weight"), [2, 32, 1, 1]);
        assert!(!variables.contains_key("direction_head.bias"));
        assert!(!variables.contains_key("stem.conv.bias"));
        let trainable: i64 = var_store
            .trainable_variables()
            .iter()
            .map(|v| v.numel() as i64)
            .sum();
        // Encoder convs 290 k, decoder convs 525 k, heads 642, batch-norm scales and shifts.
        assert_eq!(trainable, 818_226);
    }
}
