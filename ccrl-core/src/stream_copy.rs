//! Copies into memory that will not be read again soon, past the caches.
//!
//! The actor's forward pass writes every step's activations to a tape that
//! the reverse pass reads only after all chunks have run forward, long
//! after it has left the caches. An ordinary store first reads the line
//! it writes into the cache (to merge the rest of it); a streaming store
//! writes the whole line straight to memory, so the tape costs one trip to
//! memory instead of two.

/// Copies `src` into `dst` (the same length) with streaming stores where
/// the processor has them, and makes the copy visible to other threads
/// before returning. The values are copied exactly.
pub fn copy_streaming<T: Copy>(dst: &mut [T], src: &[T]) {
    assert_eq!(dst.len(), src.len(), "copy_streaming: lengths differ");
    #[cfg(target_arch = "x86_64")]
    {
        x86::copy(dst, src);
    }
    #[cfg(not(target_arch = "x86_64"))]
    dst.copy_from_slice(src);
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use core::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_sfence, _mm_stream_si128};

    /// Bytes of one streaming store.
    const LANE: usize = 16;

    pub(super) fn copy<T: Copy>(dst: &mut [T], src: &[T]) {
        let bytes = std::mem::size_of_val(dst);
        let (d, s) = (dst.as_mut_ptr().cast::<u8>(), src.as_ptr().cast::<u8>());
        // The streaming store needs a 16-byte aligned destination: the
        // bytes before the first aligned address, and those after the last
        // whole lane, are copied plainly.
        let head = d.align_offset(LANE).min(bytes);
        let lanes = (bytes - head) / LANE;
        let tail = head + lanes * LANE;
        // SAFETY: `dst` and `src` are distinct slices of `bytes` bytes (one
        // is borrowed mutably); every offset below is under `bytes`, the
        // stores at `d + head + k LANE` are 16-byte aligned, and SSE2 (the
        // x86-64 baseline) provides both intrinsics. `T: Copy` has no drop
        // glue, so copying its bytes is copying its values.
        unsafe {
            std::ptr::copy_nonoverlapping(s, d, head);
            for k in 0..lanes {
                let at = head + k * LANE;
                let v = _mm_loadu_si128(s.add(at).cast::<__m128i>());
                _mm_stream_si128(d.add(at).cast::<__m128i>(), v);
            }
            std::ptr::copy_nonoverlapping(s.add(tail), d.add(tail), bytes - tail);
            // Streaming stores are weakly ordered: fence them before the
            // tape is handed to another thread.
            _mm_sfence();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copies_every_value_at_any_alignment_and_length() {
        let src: Vec<f32> = (0..1000).map(|i| (i as f32).sin() * 1e3 + 0.5).collect();
        for offset in 0..5 {
            for len in [0, 1, 3, 4, 5, 17, 64, 257, 990] {
                let mut dst = vec![f32::NAN; 1000];
                copy_streaming(&mut dst[offset..offset + len], &src[..len]);
                assert!(dst[..offset].iter().all(|v| v.is_nan()), "wrote before the range");
                assert!(dst[offset + len..].iter().all(|v| v.is_nan()), "wrote past the range");
                let got: Vec<u32> = dst[offset..offset + len].iter().map(|v| v.to_bits()).collect();
                let want: Vec<u32> = src[..len].iter().map(|v| v.to_bits()).collect();
                assert_eq!(got, want, "offset {offset}, length {len}");
            }
        }
        let src64: Vec<f64> = (0..37).map(|i| 1.0 / (i as f64 + 0.25)).collect();
        let mut dst64 = vec![0.0; 37];
        copy_streaming(&mut dst64, &src64);
        assert_eq!(dst64, src64);
    }
}
