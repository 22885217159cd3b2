//! Bit timing of classic CAN 2.0A data frames: exact length of a given frame (with the
//! stuff bits its actual bits need), the worst case for a data length, and load arithmetic.
//!
//! Field layout of a standard data frame: SOF (1), identifier (11), RTR (1), IDE (1), r0 (1),
//! DLC (4), data (8 n), CRC (15): these `34 + 8 n` bits are subject to bit stuffing (a
//! complementary bit after five equal ones). Then CRC delimiter (1), ACK slot and delimiter
//! (2), end of frame (7) and the intermission (3) that separates it from the next frame:
//! `47 + 8 n` bits before stuffing, 111 for 8 bytes, at most 135 with worst-case stuffing.

use super::CanFrame;

/// Bits of a data frame with `data_len` bytes, before stuffing, including the 3-bit
/// intermission.
pub const fn unstuffed_frame_bits(data_len: usize) -> u32 {
    47 + 8 * data_len as u32
}

/// The most stuff bits a frame with `data_len` data bytes can need: one per four bits of the
/// stuffed region after the first (`(34 + 8 n - 1) / 4`).
pub const fn worst_case_stuff_bits(data_len: usize) -> u32 {
    (34 + 8 * data_len as u32 - 1) / 4
}

/// Worst-case length of a data frame with `data_len` bytes, intermission included.
pub const fn worst_case_frame_bits(data_len: usize) -> u32 {
    unstuffed_frame_bits(data_len) + worst_case_stuff_bits(data_len)
}

/// CRC-15/CAN (polynomial 0x4599) over a sequence of bits, most significant first.
pub fn crc15(bits: &[bool]) -> u16 {
    crc15_of(bits.iter().copied())
}

fn crc15_of(bits: impl Iterator<Item = bool>) -> u16 {
    let mut crc: u16 = 0;
    for bit in bits {
        let next = bit ^ ((crc >> 14) & 1 == 1);
        crc = (crc << 1) & 0x7FFF;
        if next {
            crc ^= 0x4599;
        }
    }
    crc
}

/// The stuffed region (SOF through CRC, at most `34 + 64 = 98` bits) packed into the
/// low `len` bits of a `u128`, first bit on the wire most significant: the frame's bits
/// without a heap allocation, for the simulated bus, which times every frame it carries.
#[derive(Clone, Copy)]
struct PackedBits {
    bits: u128,
    len: u32,
}

impl PackedBits {
    fn push(&mut self, value: u64, width: u32) {
        self.bits = (self.bits << width) | u128::from(value & ((1 << width) - 1));
        self.len += width;
    }

    /// The bits, first on the wire first.
    fn iter(self) -> impl Iterator<Item = bool> {
        (0..self.len).rev().map(move |i| (self.bits >> i) & 1 == 1)
    }

    /// The first `len % 8` bits, then the rest as whole bytes, first on the wire first.
    fn lead_and_bytes(self) -> (impl Iterator<Item = bool>, impl Iterator<Item = u8>) {
        let bytes = self.len / 8;
        let lead = PackedBits {
            bits: self.bits >> (8 * bytes),
            len: self.len % 8,
        };
        (
            lead.iter(),
            (0..bytes).rev().map(move |k| (self.bits >> (8 * k)) as u8),
        )
    }

    /// [`crc15`] of these bits, a byte at a time.
    fn crc15(self) -> u16 {
        let (lead, bytes) = self.lead_and_bytes();
        let crc = crc15_of(lead);
        bytes.fold(crc, |crc, byte| {
            let index = ((crc >> 7) as u8 ^ byte) as usize;
            ((crc << 8) & 0x7FFF) ^ CRC15_TABLE[index]
        })
    }

    /// [`count_stuff_bits`] of these bits, a byte at a time.
    fn stuff_bits(self) -> u32 {
        if self.len == 0 {
            return 0;
        }
        // The first bit starts a run of one, whatever its level.
        let first = (self.bits >> (self.len - 1)) & 1 == 1;
        let rest = PackedBits {
            bits: self.bits,
            len: self.len - 1,
        };
        let (lead, bytes) = rest.lead_and_bytes();
        let (mut last, mut run, mut stuffed) = (first, 1u8, 0u32);
        for bit in lead {
            let (l, r, s) = stuff_step(last, run, bit);
            (last, run, stuffed) = (l, r, stuffed + u32::from(s));
        }
        for byte in bytes {
            let state = usize::from(last) * 4 + usize::from(run - 1);
            let entry = STUFF_TABLE[state][usize::from(byte)];
            stuffed += u32::from(entry >> 4);
            last = entry & 0x0F >= 4;
            run = (entry & 0x03) + 1;
        }
        stuffed
    }

    fn stuffed_region(frame: &CanFrame) -> Self {
        let data = frame.data();
        let mut p = PackedBits { bits: 0, len: 0 };
        p.push(0, 1); // SOF, dominant
        p.push(u64::from(frame.id().raw()), 11);
        p.push(0, 3); // RTR (data frame), IDE (standard id), r0
        p.push(data.len() as u64, 4); // DLC
        for &byte in data {
            p.push(u64::from(byte), 8);
        }
        let crc = p.crc15();
        p.push(u64::from(crc), 15);
        p
    }
}

/// The bits of the stuffed region of `frame` (SOF through CRC), before stuffing.
pub fn stuffed_region_bits(frame: &CanFrame) -> Vec<bool> {
    PackedBits::stuffed_region(frame).iter().collect()
}

/// Number of stuff bits the transmitter inserts into `bits`: after five consecutive equal
/// bits (stuff bits included in the count) it inserts one of the opposite level.
pub fn count_stuff_bits(bits: &[bool]) -> u32 {
    count_stuff_bits_of(bits.iter().copied())
}

fn count_stuff_bits_of(bits: impl Iterator<Item = bool>) -> u32 {
    let mut stuffed = 0;
    let mut run = 0;
    let mut last: Option<bool> = None;
    for b in bits {
        if Some(b) == last {
            run += 1;
        } else {
            last = Some(b);
            run = 1;
        }
        if run == 5 {
            stuffed += 1;
            // The stuff bit has the opposite level and starts a new run of one.
            last = Some(!b);
            run = 1;
        }
    }
    stuffed
}

/// Exact length on the wire of `frame` (stuff bits from its actual content, intermission
/// included).
pub fn frame_bits(frame: &CanFrame) -> u32 {
    let region = PackedBits::stuffed_region(frame);
    unstuffed_frame_bits(frame.data().len()) + region.stuff_bits()
}

/// One bit of the stuffing rule on the state `(last level, run length 1..=4)`: the new
/// state and whether a stuff bit follows.
const fn stuff_step(last: bool, run: u8, bit: bool) -> (bool, u8, bool) {
    let run = if bit == last { run + 1 } else { 1 };
    if run == 5 {
        // The stuff bit has the opposite level and starts a new run of one.
        (!bit, 1, true)
    } else {
        (bit, run, false)
    }
}

/// The stuffing rule over a byte, most significant bit first, from each of the 8 states
/// `last * 4 + run − 1`: the state after it (low nibble) and the stuff bits inserted (high).
const STUFF_TABLE: [[u8; 256]; 8] = {
    let mut table = [[0u8; 256]; 8];
    let mut state = 0;
    while state < 8 {
        let mut byte = 0;
        while byte < 256 {
            let (mut last, mut run, mut stuffed) = (state >= 4, (state % 4) as u8 + 1, 0u8);
            let mut i = 8;
            while i > 0 {
                i -= 1;
                let (l, r, s) = stuff_step(last, run, (byte >> i) & 1 == 1);
                last = l;
                run = r;
                stuffed += s as u8;
            }
            table[state][byte] = (stuffed << 4) | ((last as u8) * 4 + run - 1);
            byte += 1;
        }
        state += 1;
    }
    table
};

/// CRC-15/CAN of each byte on a zero register (the byte-wise form of [`crc15`]).
const CRC15_TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
    let mut byte = 0;
    while byte < 256 {
        let mut crc = (byte as u16) << 7;
        let mut i = 0;
        while i < 8 {
            let top = (crc >> 14) & 1 == 1;
            crc = (crc << 1) & 0x7FFF;
            if top {
                crc ^= 0x4599;
            }
            i += 1;
        }
        table[byte] = crc;
        byte += 1;
    }
    table
};

/// Transmission time of `bits` at `bitrate_bps`, in nanoseconds (rounded up).
pub fn bits_to_ns(bits: u32, bitrate_bps: u32) -> u64 {
    let bitrate = u64::from(bitrate_bps.max(1));
    (u64::from(bits) * 1_000_000_000).div_ceil(bitrate)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::CanId;

    #[test]
    fn design_brief_figures() {
        // docs/DESIGN.md §6: 111 bits, 135 with worst-case stuffing, ~7,400 frames/s at 1 Mbps.
        assert_eq!(unstuffed_frame_bits(8), 111);
        assert_eq!(worst_case_frame_bits(8), 135);
        assert_eq!(1_000_000 / worst_case_frame_bits(8), 7407);
        assert_eq!(worst_case_frame_bits(0), 47 + 8);
    }

    #[test]
    fn crc15_of_known_frame() {
        // The CRC of the bits themselves followed by the CRC is zero (a CRC property, not a
        // re-typed formula): append the CRC and recompute.
        let f = CanFrame::new(CanId::new(0x123).unwrap(), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        let bits = stuffed_region_bits(&f);
        assert_eq!(crc15(&bits), 0);
    }

    #[test]
    fn stuffing_counts_runs_including_stuff_bits() {
        // Five zeros need one stuff bit; nine zeros: 00000 s 0000 -> the stuffed one starts a
        // new run, so the next four zeros give no second stuff bit.
        assert_eq!(count_stuff_bits(&[false; 5]), 1);
        assert_eq!(count_stuff_bits(&[false; 9]), 1);
        assert_eq!(count_stuff_bits(&[false; 10]), 2);
        assert_eq!(count_stuff_bits(&[false; 4]), 0);
        let alternating: Vec<bool> = (0..64).map(|i| i % 2 == 0).collect();
        assert_eq!(count_stuff_bits(&alternating), 0);
    }

    #[test]
    fn exact_length_within_bounds() {
        for id in [0u16, 0x7FF, 0x555, 0x0AA] {
            for data in [[0u8; 8], [0xFF; 8], [0x55; 8], [0x0F; 8]] {
                let f = CanFrame::new(CanId::new(id).unwrap(), &data).unwrap();
                let bits = frame_bits(&f);
                assert!(bits >= unstuffed_frame_bits(8));
                assert!(bits <= worst_case_frame_bits(8), "{id:#x} {data:?}: {bits}");
            }
        }
        // All-zero id and data are a long dominant run: stuffing is heavy.
        let zeros = CanFrame::new(CanId::new(0).unwrap(), &[0; 8]).unwrap();
        assert!(frame_bits(&zeros) >= 111 + 16);
    }

    #[test]
    fn the_packed_region_is_the_frame_bit_by_bit() {
        // Against the layout written out field by field, for every data length and a spread
        // of ids and bytes: SOF, id, RTR/IDE/r0, DLC, data, then a CRC that checks (zero).
        // Bytes from a xorshift, a third of them 0x00 or 0xFF so that long runs cross the
        // byte boundaries the table-driven count and CRC work on.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for len in 0..=8usize {
            for _ in 0..300 {
                let id = (next() & 0x7FF) as u16;
                let data: Vec<u8> = (0..len)
                    .map(|_| match next() % 6 {
                        0 => 0x00,
                        1 => 0xFF,
                        r => ((r * 0x3B) ^ (next() >> 11)) as u8,
                    })
                    .collect();
                let f = CanFrame::new(CanId::new(id).unwrap(), &data).unwrap();
                let bits = stuffed_region_bits(&f);
                assert_eq!(bits.len(), 34 + 8 * len);
                let mut expected = vec![false];
                expected.extend((0..11).rev().map(|i| (id >> i) & 1 == 1));
                expected.extend([false; 3]);
                expected.extend((0..4).rev().map(|i| (len >> i) & 1 == 1));
                for b in &data {
                    expected.extend((0..8).rev().map(|i| (b >> i) & 1 == 1));
                }
                assert_eq!(bits[..19 + 8 * len], expected[..], "{id:#x} {data:?}");
                assert_eq!(crc15(&bits), 0, "{id:#x} {data:?}");
                assert_eq!(
                    frame_bits(&f),
                    unstuffed_frame_bits(len) + count_stuff_bits(&bits)
                );
            }
        }
    }

    #[test]
    fn bits_to_time() {
        assert_eq!(bits_to_ns(135, 1_000_000), 135_000);
        assert_eq!(bits_to_ns(1, 3), 333_333_334);
    }
}
