//! The few vector operations the semi-global matcher needs, on lanes of `u16`, with one backend
//! per instruction set: AVX2 (16 lanes, chosen at run time on x86_64), SSE2 (8 lanes, the x86_64
//! baseline), NEON (8 lanes, aarch64) and a portable scalar reference (8 lanes in an array).
//!
//! The matcher's kernels are written once, generic over [`Lanes`], and instantiated per backend
//! inside a function compiled for that instruction set (`#[target_feature]`), so each backend
//! produces bit-identical results; `tests` compare every available backend against the scalar
//! one. Values stay below `0x8000`, so signed 16-bit minimum (all SSE2 has) equals unsigned.

/// Which implementation runs the vector kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Backend {
    /// Portable code, the reference the others must match exactly.
    Scalar,
    /// x86_64 baseline (every x86_64 CPU).
    Sse2,
    /// x86_64 with AVX2 (detected at run time).
    Avx2,
    /// aarch64 Advanced SIMD (every aarch64 CPU, the Raspberry Pi 4 included).
    Neon,
}

impl Backend {
    /// The fastest backend this CPU supports.
    pub fn best() -> Backend {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                return Backend::Avx2;
            }
            Backend::Sse2
        }
        #[cfg(target_arch = "aarch64")]
        {
            Backend::Neon
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        {
            Backend::Scalar
        }
    }

    /// Every backend this CPU can run (the scalar one included).
    pub fn available() -> Vec<Backend> {
        let mut v = vec![Backend::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            v.push(Backend::Sse2);
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(Backend::Avx2);
            }
        }
        #[cfg(target_arch = "aarch64")]
        v.push(Backend::Neon);
        v
    }

    /// Whether this CPU can run the backend.
    pub fn is_available(self) -> bool {
        Backend::available().contains(&self)
    }

    /// Number of `u16` lanes per vector.
    pub fn lanes(self) -> usize {
        match self {
            Backend::Avx2 => 16,
            _ => 8,
        }
    }

    /// Lower-case name (`scalar`, `sse2`, `avx2`, `neon`).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Scalar => "scalar",
            Backend::Sse2 => "sse2",
            Backend::Avx2 => "avx2",
            Backend::Neon => "neon",
        }
    }
}

/// A vector of `u16` lanes. All pointer arguments must be valid for `LANES` elements (`u16`)
/// or `LANES` census words (`u64`); no alignment is required.
pub trait Lanes: Copy {
    const LANES: usize;
    /// # Safety
    /// `p` valid for `LANES` reads.
    unsafe fn load(p: *const u16) -> Self;
    /// # Safety
    /// `p` valid for `LANES` writes.
    unsafe fn store(self, p: *mut u16);
    fn splat(v: u16) -> Self;
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn min(self, o: Self) -> Self;
    /// Minimum over the lanes.
    fn hmin(self) -> u16;
    /// Bits per lane in [`Lanes::eq_lanes`] masks.
    const LANE_BITS: u32;
    /// A mask with `LANE_BITS` set bits for every lane where `self == o` (lane 0 lowest).
    fn eq_lanes(self, o: Self) -> u64;
    /// Index of the first lane equal to `v`.
    #[inline(always)]
    fn first_eq(self, v: u16) -> Option<usize> {
        let m = self.eq_lanes(Self::splat(v));
        (m != 0).then(|| (m.trailing_zeros() / Self::LANE_BITS) as usize)
    }
    /// Lane `i` = number of bits that differ between `a` and `b[i]`.
    /// # Safety
    /// `b` valid for `LANES` reads.
    unsafe fn hamming(a: u64, b: *const u64) -> Self;
}

/// The portable reference backend.
#[derive(Clone, Copy, Debug)]
pub struct Scalar([u16; 8]);

impl Lanes for Scalar {
    const LANES: usize = 8;
    #[inline(always)]
    unsafe fn load(p: *const u16) -> Self {
        let mut v = [0u16; 8];
        for (i, e) in v.iter_mut().enumerate() {
            // SAFETY: the caller guarantees 8 readable elements.
            *e = unsafe { *p.add(i) };
        }
        Scalar(v)
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut u16) {
        for (i, &e) in self.0.iter().enumerate() {
            // SAFETY: the caller guarantees 8 writable elements.
            unsafe { *p.add(i) = e };
        }
    }
    #[inline(always)]
    fn splat(v: u16) -> Self {
        Scalar([v; 8])
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Scalar(std::array::from_fn(|i| self.0[i].wrapping_add(o.0[i])))
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Scalar(std::array::from_fn(|i| self.0[i].wrapping_sub(o.0[i])))
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        Scalar(std::array::from_fn(|i| self.0[i].min(o.0[i])))
    }
    #[inline(always)]
    fn hmin(self) -> u16 {
        *self.0.iter().min().expect("8 lanes")
    }
    const LANE_BITS: u32 = 1;
    #[inline(always)]
    fn eq_lanes(self, o: Self) -> u64 {
        let mut m = 0;
        for i in 0..8 {
            m |= ((self.0[i] == o.0[i]) as u64) << i;
        }
        m
    }
    #[inline(always)]
    unsafe fn hamming(a: u64, b: *const u64) -> Self {
        // SAFETY: the caller guarantees 8 readable census words.
        Scalar(std::array::from_fn(|i| {
            (a ^ unsafe { *b.add(i) }).count_ones() as u16
        }))
    }
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Sse2};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Lanes;
    use std::arch::x86_64::*;

    /// SSE2: 8 lanes in an `__m128i`.
    #[derive(Clone, Copy)]
    pub struct Sse2(__m128i);

    /// Per-byte population count with SSE2 only (SWAR), summed per 64-bit half by `psadbw`.
    #[inline(always)]
    unsafe fn popcnt_epi64_sse2(x: __m128i) -> __m128i {
        unsafe {
            let m1 = _mm_set1_epi8(0x55);
            let m2 = _mm_set1_epi8(0x33);
            let m4 = _mm_set1_epi8(0x0f);
            let x = _mm_sub_epi8(x, _mm_and_si128(_mm_srli_epi16(x, 1), m1));
            let x = _mm_add_epi8(
                _mm_and_si128(x, m2),
                _mm_and_si128(_mm_srli_epi16(x, 2), m2),
            );
            let x = _mm_and_si128(_mm_add_epi8(x, _mm_srli_epi16(x, 4)), m4);
            _mm_sad_epu8(x, _mm_setzero_si128())
        }
    }

    impl Lanes for Sse2 {
        const LANES: usize = 8;
        #[inline(always)]
        unsafe fn load(p: *const u16) -> Self {
            unsafe { Sse2(_mm_loadu_si128(p as *const __m128i)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut u16) {
            unsafe { _mm_storeu_si128(p as *mut __m128i, self.0) }
        }
        #[inline(always)]
        fn splat(v: u16) -> Self {
            unsafe { Sse2(_mm_set1_epi16(v as i16)) }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { Sse2(_mm_add_epi16(self.0, o.0)) }
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            unsafe { Sse2(_mm_sub_epi16(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            unsafe { Sse2(_mm_min_epi16(self.0, o.0)) }
        }
        #[inline(always)]
        fn hmin(self) -> u16 {
            unsafe {
                let m = _mm_min_epi16(self.0, _mm_shuffle_epi32(self.0, 0x4e));
                let m = _mm_min_epi16(m, _mm_shuffle_epi32(m, 0xb1));
                let m = _mm_min_epi16(m, _mm_srli_epi32(m, 16));
                _mm_cvtsi128_si32(m) as u16
            }
        }
        const LANE_BITS: u32 = 2;
        #[inline(always)]
        fn eq_lanes(self, o: Self) -> u64 {
            unsafe { _mm_movemask_epi8(_mm_cmpeq_epi16(self.0, o.0)) as u32 as u64 }
        }
        #[inline(always)]
        unsafe fn hamming(a: u64, b: *const u64) -> Self {
            unsafe {
                let av = _mm_set1_epi64x(a as i64);
                let c = |i: usize| {
                    popcnt_epi64_sse2(_mm_xor_si128(
                        av,
                        _mm_loadu_si128(b.add(2 * i) as *const __m128i),
                    ))
                };
                // Each `c` holds two counts in 32-bit lanes 0 and 2; two rounds of packing put
                // the eight counts in order.
                let ab = _mm_packs_epi32(c(0), c(1));
                let cd = _mm_packs_epi32(c(2), c(3));
                Sse2(_mm_packs_epi32(ab, cd))
            }
        }
    }

    /// AVX2: 16 lanes in an `__m256i`.
    #[derive(Clone, Copy)]
    pub struct Avx2(__m256i);

    impl Lanes for Avx2 {
        const LANES: usize = 16;
        #[inline(always)]
        unsafe fn load(p: *const u16) -> Self {
            unsafe { Avx2(_mm256_loadu_si256(p as *const __m256i)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut u16) {
            unsafe { _mm256_storeu_si256(p as *mut __m256i, self.0) }
        }
        #[inline(always)]
        fn splat(v: u16) -> Self {
            unsafe { Avx2(_mm256_set1_epi16(v as i16)) }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_add_epi16(self.0, o.0)) }
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_sub_epi16(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_min_epu16(self.0, o.0)) }
        }
        #[inline(always)]
        fn hmin(self) -> u16 {
            unsafe {
                let m = _mm_min_epu16(
                    _mm256_castsi256_si128(self.0),
                    _mm256_extracti128_si256(self.0, 1),
                );
                _mm_cvtsi128_si32(_mm_minpos_epu16(m)) as u16
            }
        }
        const LANE_BITS: u32 = 2;
        #[inline(always)]
        fn eq_lanes(self, o: Self) -> u64 {
            unsafe { _mm256_movemask_epi8(_mm256_cmpeq_epi16(self.0, o.0)) as u32 as u64 }
        }
        #[inline(always)]
        unsafe fn hamming(a: u64, b: *const u64) -> Self {
            unsafe {
                let av = _mm256_set1_epi64x(a as i64);
                let lut = _mm256_setr_epi8(
                    0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4, 0, 1, 1, 2, 1, 2, 2, 3, 1, 2,
                    2, 3, 2, 3, 3, 4,
                );
                let low = _mm256_set1_epi8(0x0f);
                let c = |i: usize| {
                    let x =
                        _mm256_xor_si256(av, _mm256_loadu_si256(b.add(4 * i) as *const __m256i));
                    let lo = _mm256_shuffle_epi8(lut, _mm256_and_si256(x, low));
                    let hi =
                        _mm256_shuffle_epi8(lut, _mm256_and_si256(_mm256_srli_epi16(x, 4), low));
                    _mm256_sad_epu8(_mm256_add_epi8(lo, hi), _mm256_setzero_si256())
                };
                // Counts of words 4i..4i+4 sit in the 64-bit lanes of c(i). Packing works per
                // 128-bit half, so the result is reordered with a 64-bit then a 32-bit shuffle.
                let ab = _mm256_packs_epi32(c(0), c(1));
                let cd = _mm256_packs_epi32(c(2), c(3));
                let p = _mm256_packs_epi32(ab, cd);
                let p = _mm256_permute4x64_epi64(p, 0b11_01_10_00);
                Avx2(_mm256_shuffle_epi32(p, 0b11_01_10_00))
            }
        }
    }
}

#[cfg(target_arch = "aarch64")]
pub use arm::Neon;

#[cfg(target_arch = "aarch64")]
mod arm {
    use super::Lanes;
    use std::arch::aarch64::*;

    /// NEON: 8 lanes in a `uint16x8_t`.
    #[derive(Clone, Copy)]
    pub struct Neon(uint16x8_t);

    impl Lanes for Neon {
        const LANES: usize = 8;
        #[inline(always)]
        unsafe fn load(p: *const u16) -> Self {
            unsafe { Neon(vld1q_u16(p)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut u16) {
            unsafe { vst1q_u16(p, self.0) }
        }
        #[inline(always)]
        fn splat(v: u16) -> Self {
            unsafe { Neon(vdupq_n_u16(v)) }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { Neon(vaddq_u16(self.0, o.0)) }
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            unsafe { Neon(vsubq_u16(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            unsafe { Neon(vminq_u16(self.0, o.0)) }
        }
        #[inline(always)]
        fn hmin(self) -> u16 {
            unsafe { vminvq_u16(self.0) }
        }
        const LANE_BITS: u32 = 8;
        #[inline(always)]
        fn eq_lanes(self, o: Self) -> u64 {
            unsafe {
                // Narrow each 16-bit lane to 8 bits: one byte per lane, 0xff where equal.
                let eq = vceqq_u16(self.0, o.0);
                vget_lane_u64(vreinterpret_u64_u8(vmovn_u16(eq)), 0)
            }
        }
        #[inline(always)]
        unsafe fn hamming(a: u64, b: *const u64) -> Self {
            unsafe {
                let av = vdupq_n_u64(a);
                let c = |i: usize| {
                    vcntq_u8(vreinterpretq_u8_u64(veorq_u64(av, vld1q_u64(b.add(2 * i)))))
                };
                // Pairwise byte sums, three times: byte i of the result is word i's count.
                let s01 = vpaddq_u8(c(0), c(1));
                let s23 = vpaddq_u8(c(2), c(3));
                let s = vpaddq_u8(s01, s23);
                let s = vpaddq_u8(s, s);
                Neon(vmovl_u8(vget_low_u8(s)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(seed: u64, n: usize) -> Vec<u64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                s
            })
            .collect()
    }

    #[inline(always)]
    fn check<V: Lanes>() {
        let data: Vec<u16> = (0..64u16).map(|i| (i * 37 + 11) % 700).collect();
        let n = V::LANES;
        let mut out = vec![0u16; n];
        unsafe {
            let a = V::load(data.as_ptr());
            let b = V::load(data.as_ptr().add(n));
            a.add(b).store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == data[i] + data[n + i]));
            a.min(b).store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == data[i].min(data[n + i])));
            a.add(V::splat(1000)).sub(b).store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == data[i] + 1000 - data[n + i]));
            assert_eq!(a.hmin(), *data[..n].iter().min().unwrap());
            assert_eq!(
                a.first_eq(data[3]),
                data[..n].iter().position(|&v| v == data[3])
            );
            assert_eq!(a.first_eq(9999), None);
            let m = a.eq_lanes(b.min(a));
            for i in 0..n {
                let bits = (m >> (i as u32 * V::LANE_BITS)) & ((1 << V::LANE_BITS) - 1);
                assert_eq!(bits != 0, data[i] <= data[n + i]);
            }
            let w = words(7, n);
            for &x in &words(99, 5) {
                V::hamming(x, w.as_ptr()).store(out.as_mut_ptr());
                for i in 0..n {
                    assert_eq!(out[i] as u32, (x ^ w[i]).count_ones());
                }
            }
        }
    }

    #[test]
    fn scalar_ops() {
        check::<Scalar>();
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn x86_ops() {
        check::<Sse2>();
        if Backend::Avx2.is_available() {
            #[target_feature(enable = "avx2")]
            unsafe fn run() {
                check::<Avx2>();
            }
            unsafe { run() };
        }
    }

    #[cfg(target_arch = "aarch64")]
    #[test]
    fn neon_ops() {
        check::<Neon>();
    }
}
