//! Packet encoder for tests, benches and fuzz seeds: a sensor turning at a constant rate,
//! written into the documented packet layout. Not part of the stable API.

use super::raw::{
    BLOCKS, BLOCK_LEN, CHANNELS, PACKET_LEN, PRODUCT_ID_OFFSET, RETURN_MODE_OFFSET, STAMP_OFFSET,
};
use super::{Model, ReturnMode};

/// A sensor turning at a constant `step_cdeg` (0.01°) per firing block duration.
#[derive(Debug, Clone, Copy)]
pub struct Synth {
    pub model: Model,
    pub mode: ReturnMode,
    /// Azimuth advance per firing (block duration), 0.01°.
    pub step_cdeg: u32,
    /// Azimuth of the first firing of packet 0, 0.01°.
    pub start_az_cdeg: u32,
    /// Sensor stamp of packet 0, µs past the hour.
    pub start_toh_us: f64,
}

impl Synth {
    /// Firings (block azimuths) per packet: 12, or 6 in dual mode.
    pub fn firings_per_packet(&self) -> usize {
        if self.mode == ReturnMode::Dual {
            6
        } else {
            12
        }
    }

    pub fn packet_period_us(&self) -> f64 {
        self.model.block_duration_us() * self.firings_per_packet() as f64
    }

    /// Rotation rate this synthetic sensor turns at.
    pub fn rpm(&self) -> f64 {
        self.step_cdeg as f64 / 36000.0 / (self.model.block_duration_us() * 1e-6) * 60.0
    }

    /// Sensor stamp of packet `k`, µs past the hour (not wrapped).
    pub fn packet_toh_us(&self, k: u64) -> f64 {
        self.start_toh_us + k as f64 * self.packet_period_us()
    }

    /// Block azimuth of firing `firing` of packet `k`, 0.01°.
    pub fn block_azimuth_cdeg(&self, k: u64, firing: usize) -> u16 {
        let f = k * self.firings_per_packet() as u64 + firing as u64;
        ((self.start_az_cdeg as u64 + self.step_cdeg as u64 * f) % 36000) as u16
    }

    /// Packet `k`; `ret(firing, channel)` gives [(distance raw, reflectivity); 2]: element 0
    /// is the only return in single mode and the last return in dual mode, element 1 the
    /// strongest return in dual mode.
    pub fn packet(
        &self,
        k: u64,
        mut ret: impl FnMut(usize, usize) -> [(u16, u8); 2],
    ) -> [u8; PACKET_LEN] {
        let mut azimuths = [0u16; BLOCKS];
        let mut dist = [[0u16; CHANNELS]; BLOCKS];
        let mut refl = [[0u8; CHANNELS]; BLOCKS];
        let dual = self.mode == ReturnMode::Dual;
        for firing in 0..self.firings_per_packet() {
            let az = self.block_azimuth_cdeg(k, firing);
            for ch in 0..CHANNELS {
                let r = ret(firing, ch);
                if dual {
                    for (j, &(d, i)) in r.iter().enumerate() {
                        dist[2 * firing + j][ch] = d;
                        refl[2 * firing + j][ch] = i;
                    }
                } else {
                    dist[firing][ch] = r[0].0;
                    refl[firing][ch] = r[0].1;
                }
            }
            if dual {
                azimuths[2 * firing] = az;
                azimuths[2 * firing + 1] = az;
            } else {
                azimuths[firing] = az;
            }
        }
        let toh = (self.packet_toh_us(k).round() as u64 % 3_600_000_000) as u32;
        encode_packet(
            self.model.product_id(),
            self.mode,
            toh,
            &azimuths,
            &dist,
            &refl,
        )
    }
}

/// Write the raw fields into the 1206-byte layout.
pub fn encode_packet(
    product_id: u8,
    mode: ReturnMode,
    toh_us: u32,
    azimuth_cdeg: &[u16; BLOCKS],
    distance_raw: &[[u16; CHANNELS]; BLOCKS],
    reflectivity: &[[u8; CHANNELS]; BLOCKS],
) -> [u8; PACKET_LEN] {
    let mut p = [0u8; PACKET_LEN];
    for b in 0..BLOCKS {
        let o = b * BLOCK_LEN;
        p[o] = 0xFF;
        p[o + 1] = 0xEE;
        p[o + 2..o + 4].copy_from_slice(&azimuth_cdeg[b].to_le_bytes());
        for ch in 0..CHANNELS {
            let c = o + 4 + ch * 3;
            p[c..c + 2].copy_from_slice(&distance_raw[b][ch].to_le_bytes());
            p[c + 2] = reflectivity[b][ch];
        }
    }
    p[STAMP_OFFSET..STAMP_OFFSET + 4].copy_from_slice(&toh_us.to_le_bytes());
    p[RETURN_MODE_OFFSET] = mode.byte();
    p[PRODUCT_ID_OFFSET] = product_id;
    p
}
