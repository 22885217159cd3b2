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
    let mut crc: u16 = 0;
    for &bit in bits {
        let next = bit ^ ((crc >> 14) & 1 == 1);
        crc = (crc << 1) & 0x7FFF;
        if next {
            crc ^= 0x4599;
        }
    }
    crc
}

/// The bits of the stuffed region of `frame` (SOF through CRC), before stuffing.
pub fn stuffed_region_bits(frame: &CanFrame) -> Vec<bool> {
    let data = frame.data();
    let mut bits = Vec::with_capacity(34 + 8 * data.len());
    bits.push(false); // SOF, dominant
    let id = frame.id().raw();
    for i in (0..11).rev() {
        bits.push((id >> i) & 1 == 1);
    }
    bits.push(false); // RTR: data frame
    bits.push(false); // IDE: standard id
    bits.push(false); // r0
    let dlc = data.len() as u8;
    for i in (0..4).rev() {
        bits.push((dlc >> i) & 1 == 1);
    }
    for byte in data {
        for i in (0..8).rev() {
            bits.push((byte >> i) & 1 == 1);
        }
    }
    let crc = crc15(&bits);
    for i in (0..15).rev() {
        bits.push((crc >> i) & 1 == 1);
    }
    bits
}

/// Number of stuff bits the transmitter inserts into `bits`: after five consecutive equal
/// bits (stuff bits included in the count) it inserts one of the opposite level.
pub fn count_stuff_bits(bits: &[bool]) -> u32 {
    let mut stuffed = 0;
    let mut run = 0;
    let mut last: Option<bool> = None;
    for &b in bits {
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
    let region = stuffed_region_bits(frame);
    unstuffed_frame_bits(frame.data().len()) + count_stuff_bits(&region)
}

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
    fn bits_to_time() {
        assert_eq!(bits_to_ns(135, 1_000_000), 135_000);
        assert_eq!(bits_to_ns(1, 3), 333_333_334);
    }
}
