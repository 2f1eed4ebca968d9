//! Per-channel mean and standard deviation of range images over valid pixels, accumulated per
//! scan (so a split change recombines them without rereading images).

use serde::{Deserialize, Serialize};

/// Sums over the valid pixels of one or more images, one entry per channel.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ChannelSums {
    pub count: u64,
    pub sum: Vec<f64>,
    pub sum_sq: Vec<f64>,
}

/// Mean and standard deviation of one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelStat {
    pub channel: String,
    pub mean: f64,
    pub std: f64,
}

/// Channel counts up to which [`ChannelSums::of_image`] sums in stack arrays.
const LOCAL_CHANNELS: usize = 16;

/// Adds each valid pixel's values and squares into `sum` and `sum_sq` (`channels` long);
/// returns the number of valid pixels.
#[inline(always)]
fn accumulate(
    image: &[f32],
    channels: usize,
    valid_channel: usize,
    sum: &mut [f64],
    sum_sq: &mut [f64],
) -> u64 {
    let mut count = 0;
    for px in image.chunks_exact(channels) {
        if px[valid_channel] == 0.0 {
            continue;
        }
        count += 1;
        for ((a, q), &v) in sum.iter_mut().zip(sum_sq.iter_mut()).zip(px) {
            let v = v as f64;
            *a += v;
            *q += v * v;
        }
    }
    count
}

impl ChannelSums {
    /// Sums over the pixels of `image` (pixels × `channels`, row-major) whose `valid_channel`
    /// is non-zero.
    pub fn of_image(image: &[f32], channels: usize, valid_channel: usize) -> ChannelSums {
        let mut s = ChannelSums {
            count: 0,
            sum: vec![0.0; channels],
            sum_sq: vec![0.0; channels],
        };
        if channels == 0 || valid_channel >= channels {
            return s;
        }
        if channels <= LOCAL_CHANNELS {
            // Accumulators on the stack, which the compiler keeps out of memory; the same loop,
            // so the same sums to the bit.
            let (mut sum, mut sum_sq) = ([0f64; LOCAL_CHANNELS], [0f64; LOCAL_CHANNELS]);
            s.count = accumulate(
                image,
                channels,
                valid_channel,
                &mut sum[..channels],
                &mut sum_sq[..channels],
            );
            s.sum.copy_from_slice(&sum[..channels]);
            s.sum_sq.copy_from_slice(&sum_sq[..channels]);
        } else {
            s.count = accumulate(image, channels, valid_channel, &mut s.sum, &mut s.sum_sq);
        }
        s
    }

    pub fn add(&mut self, other: &ChannelSums) {
        if self.sum.is_empty() {
            *self = other.clone();
            return;
        }
        self.count += other.count;
        for (a, b) in self.sum.iter_mut().zip(&other.sum) {
            *a += b;
        }
        for (a, b) in self.sum_sq.iter_mut().zip(&other.sum_sq) {
            *a += b;
        }
    }

    /// Population mean and standard deviation per channel (0, 0 with no pixel).
    pub fn stats(&self, names: &[String]) -> Vec<ChannelStat> {
        let n = self.count.max(1) as f64;
        names
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let mean = self.sum.get(k).copied().unwrap_or(0.0) / n;
                let var = self.sum_sq.get(k).copied().unwrap_or(0.0) / n - mean * mean;
                ChannelStat {
                    channel: name.clone(),
                    mean: if self.count == 0 { 0.0 } else { mean },
                    std: if self.count == 0 {
                        0.0
                    } else {
                        var.max(0.0).sqrt()
                    },
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_two_pass_statistics_and_ignores_invalid_pixels() {
        // 2 channels, channel 1 is validity.
        let img = [1.0, 1.0, 5.0, 0.0, 3.0, 1.0, 8.0, 1.0];
        let s = ChannelSums::of_image(&img, 2, 1);
        assert_eq!(s.count, 3);
        let st = s.stats(&["a".into(), "valid".into()]);
        let vals = [1.0f64, 3.0, 8.0];
        let mean = vals.iter().sum::<f64>() / 3.0;
        let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 3.0;
        assert!((st[0].mean - mean).abs() < 1e-12);
        assert!((st[0].std - var.sqrt()).abs() < 1e-12);
        assert_eq!((st[1].mean, st[1].std), (1.0, 0.0));
        let mut both = ChannelSums::default();
        both.add(&s);
        both.add(&s);
        assert_eq!(both.count, 6);
        assert!((both.stats(&["a".into(), "v".into()])[0].mean - mean).abs() < 1e-12);
    }

    #[test]
    fn stack_and_heap_accumulators_give_the_naive_sums_to_the_bit() {
        for channels in [3usize, 12, 16, 17, 24] {
            let px = 5000;
            let img: Vec<f32> = (0..px * channels)
                .map(|i| ((i as f32) * 0.37).sin() * 100.0 + if i % 7 == 0 { 0.0 } else { 1.0 })
                .collect();
            let valid = channels - 1;
            let s = ChannelSums::of_image(&img, channels, valid);
            let (mut sum, mut sum_sq, mut count) = (vec![0f64; channels], vec![0f64; channels], 0);
            for p in img.chunks_exact(channels).filter(|p| p[valid] != 0.0) {
                count += 1;
                for k in 0..channels {
                    sum[k] += p[k] as f64;
                    sum_sq[k] += p[k] as f64 * p[k] as f64;
                }
            }
            assert_eq!(
                (s.count, &s.sum, &s.sum_sq),
                (count, &sum, &sum_sq),
                "{channels} channels"
            );
        }
    }
}
