//! The few vector operations the semi-global matcher needs, on lanes of `u16` ([`Lanes`]) and
//! of `u8` ([`ByteLanes`], twice as many), with one backend per instruction set: AVX2 (16/32
//! lanes, chosen at run time on x86_64), SSE2 (8/16 lanes, the x86_64 baseline), NEON (8/16
//! lanes, aarch64) and a portable scalar reference (arrays of 8/16).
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
            if avx2_available() {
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
            if avx2_available() {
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

    /// Number of `u16` lanes per vector (`u8` vectors have twice as many).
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

/// Whether the AVX2 backend can run: AVX2 and POPCNT (every AVX2 CPU has both).
#[cfg(target_arch = "x86_64")]
fn avx2_available() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
}

/// A vector of `u16` lanes. Pointer arguments must be valid for `LANES` elements; no alignment
/// is required.
pub trait Lanes: Copy {
    const LANES: usize;
    /// The `u8` vector of the same width (2 * LANES lanes).
    type Bytes: ByteLanes;
    /// # Safety
    /// `p` valid for `LANES` reads.
    unsafe fn load(p: *const u16) -> Self;
    /// # Safety
    /// `p` valid for `LANES` writes.
    unsafe fn store(self, p: *mut u16);
    fn splat(v: u16) -> Self;
    fn add(self, o: Self) -> Self;
    /// Minimum, exact for lane values up to [`Lanes::MAX`].
    fn min(self, o: Self) -> Self;
    /// Largest lane value [`Lanes::min`] and [`Lanes::hmin`] handle (SSE2 has only a signed
    /// minimum).
    const MAX: u16;
    fn or(self, o: Self) -> Self;
    /// Every lane shifted left by `s` bits (`s < 16`).
    fn shl(self, s: u32) -> Self;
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
    /// The bytes widened to `u16`: (lanes 0..LANES, lanes LANES..2*LANES).
    fn widen(b: Self::Bytes) -> (Self, Self);
    /// A mask with `LANE_BITS` set bits for every lane where `self < o` (values < 0x8000).
    fn lt_lanes(self, o: Self) -> u64;
    /// `[prev[LANES - 1], self[0], ..., self[LANES - 2]]`: shifts one lane up, carrying in.
    fn shift_in(self, prev: Self) -> Self;
    /// The last lane.
    fn last(self) -> u16;
}

/// A vector of `u8` lanes. Pointer arguments must be valid for `LANES` elements (or census
/// words); no alignment is required.
pub trait ByteLanes: Copy {
    const LANES: usize;
    /// # Safety
    /// `p` valid for `LANES` reads.
    unsafe fn load(p: *const u8) -> Self;
    /// # Safety
    /// `p` valid for `LANES` writes.
    unsafe fn store(self, p: *mut u8);
    fn splat(v: u8) -> Self;
    /// Saturating add.
    fn adds(self, o: Self) -> Self;
    /// Saturating subtract.
    fn subs(self, o: Self) -> Self;
    fn min(self, o: Self) -> Self;
    /// Minimum over the lanes.
    fn hmin(self) -> u8;
    /// Wrapping add.
    fn add(self, o: Self) -> Self;
    /// The lanes moved one up: lane `i` = `self[i - 1]`, lane 0 = `prev[LANES - 1]` (a path
    /// vector's values at `d - 1`, `prev` being the chunk below).
    fn shift_up(self, prev: Self) -> Self;
    /// The lanes moved one down: lane `i` = `self[i + 1]`, the last lane = `next[0]` (the values
    /// at `d + 1`, `next` being the chunk above).
    fn shift_down(self, next: Self) -> Self;
    /// The minimum over the lanes in every lane (`splat(hmin())`, without leaving the vector
    /// registers where the backend can).
    fn hmin_splat(self) -> Self {
        Self::splat(self.hmin())
    }
    /// Lane `i` = number of bits that differ between `a` and `b[i]` (0..=8): one byte plane
    /// of census Hamming distances.
    /// # Safety
    /// `b` valid for `LANES` reads.
    unsafe fn xor_popcnt(a: Self, b: *const u8) -> Self;
}

/// The portable reference backend (`u16` lanes).
#[derive(Clone, Copy, Debug)]
pub struct Scalar([u16; 8]);

/// The portable reference backend (`u8` lanes).
#[derive(Clone, Copy, Debug)]
pub struct ScalarBytes([u8; 16]);

impl Lanes for Scalar {
    const LANES: usize = 8;
    type Bytes = ScalarBytes;
    #[inline(always)]
    unsafe fn load(p: *const u16) -> Self {
        // SAFETY: the caller guarantees 8 readable elements.
        Scalar(std::array::from_fn(|i| unsafe { *p.add(i) }))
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
    fn min(self, o: Self) -> Self {
        Scalar(std::array::from_fn(|i| self.0[i].min(o.0[i])))
    }
    const MAX: u16 = u16::MAX;
    #[inline(always)]
    fn or(self, o: Self) -> Self {
        Scalar(std::array::from_fn(|i| self.0[i] | o.0[i]))
    }
    #[inline(always)]
    fn shl(self, s: u32) -> Self {
        Scalar(std::array::from_fn(|i| self.0[i] << s))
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
    fn widen(b: ScalarBytes) -> (Self, Self) {
        (
            Scalar(std::array::from_fn(|i| b.0[i] as u16)),
            Scalar(std::array::from_fn(|i| b.0[8 + i] as u16)),
        )
    }
    #[inline(always)]
    fn lt_lanes(self, o: Self) -> u64 {
        let mut m = 0;
        for i in 0..8 {
            m |= ((self.0[i] < o.0[i]) as u64) << i;
        }
        m
    }
    #[inline(always)]
    fn shift_in(self, prev: Self) -> Self {
        Scalar(std::array::from_fn(|i| {
            if i == 0 { prev.0[7] } else { self.0[i - 1] }
        }))
    }
    #[inline(always)]
    fn last(self) -> u16 {
        self.0[7]
    }
}

impl ByteLanes for ScalarBytes {
    const LANES: usize = 16;
    #[inline(always)]
    unsafe fn load(p: *const u8) -> Self {
        // SAFETY: the caller guarantees 16 readable elements.
        ScalarBytes(std::array::from_fn(|i| unsafe { *p.add(i) }))
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut u8) {
        for (i, &e) in self.0.iter().enumerate() {
            // SAFETY: the caller guarantees 16 writable elements.
            unsafe { *p.add(i) = e };
        }
    }
    #[inline(always)]
    fn splat(v: u8) -> Self {
        ScalarBytes([v; 16])
    }
    #[inline(always)]
    fn adds(self, o: Self) -> Self {
        ScalarBytes(std::array::from_fn(|i| self.0[i].saturating_add(o.0[i])))
    }
    #[inline(always)]
    fn subs(self, o: Self) -> Self {
        ScalarBytes(std::array::from_fn(|i| self.0[i].saturating_sub(o.0[i])))
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        ScalarBytes(std::array::from_fn(|i| self.0[i].min(o.0[i])))
    }
    #[inline(always)]
    fn hmin(self) -> u8 {
        *self.0.iter().min().expect("16 lanes")
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        ScalarBytes(std::array::from_fn(|i| self.0[i].wrapping_add(o.0[i])))
    }
    #[inline(always)]
    fn shift_up(self, prev: Self) -> Self {
        ScalarBytes(std::array::from_fn(|i| {
            if i == 0 { prev.0[15] } else { self.0[i - 1] }
        }))
    }
    #[inline(always)]
    fn shift_down(self, next: Self) -> Self {
        ScalarBytes(std::array::from_fn(|i| {
            if i == 15 { next.0[0] } else { self.0[i + 1] }
        }))
    }
    #[inline(always)]
    unsafe fn xor_popcnt(a: Self, b: *const u8) -> Self {
        // SAFETY: the caller guarantees 16 readable bytes.
        ScalarBytes(std::array::from_fn(|i| {
            (a.0[i] ^ unsafe { *b.add(i) }).count_ones() as u8
        }))
    }
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx2Bytes, Sse2, Sse2Bytes};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{ByteLanes, Lanes};
    use std::arch::x86_64::*;

    /// `(a.hi, b.lo)`: the low half from `a`'s high half, the high half from `b`'s low half,
    /// by an extract and an insert (on AMD Zen 1 `vperm2i128` costs 8 micro-ops, these 3).
    #[inline(always)]
    unsafe fn hi_lo(a: __m256i, b: __m256i) -> __m256i {
        unsafe {
            _mm256_inserti128_si256(
                _mm256_castsi128_si256(_mm256_extracti128_si256(a, 1)),
                _mm256_castsi256_si128(b),
                1,
            )
        }
    }

    /// SSE2: 8 `u16` lanes.
    #[derive(Clone, Copy)]
    pub struct Sse2(__m128i);
    /// SSE2: 16 `u8` lanes.
    #[derive(Clone, Copy)]
    pub struct Sse2Bytes(__m128i);

    impl Lanes for Sse2 {
        const LANES: usize = 8;
        type Bytes = Sse2Bytes;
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
        fn min(self, o: Self) -> Self {
            // Signed minimum: every value the matcher keeps in u16 lanes is below 0x8000.
            unsafe { Sse2(_mm_min_epi16(self.0, o.0)) }
        }
        const MAX: u16 = 0x7fff;
        #[inline(always)]
        fn or(self, o: Self) -> Self {
            unsafe { Sse2(_mm_or_si128(self.0, o.0)) }
        }
        #[inline(always)]
        fn shl(self, s: u32) -> Self {
            unsafe { Sse2(_mm_sll_epi16(self.0, _mm_cvtsi32_si128(s as i32))) }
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
        fn widen(b: Sse2Bytes) -> (Self, Self) {
            unsafe {
                let z = _mm_setzero_si128();
                (
                    Sse2(_mm_unpacklo_epi8(b.0, z)),
                    Sse2(_mm_unpackhi_epi8(b.0, z)),
                )
            }
        }
        #[inline(always)]
        fn lt_lanes(self, o: Self) -> u64 {
            unsafe { _mm_movemask_epi8(_mm_cmpgt_epi16(o.0, self.0)) as u32 as u64 }
        }
        #[inline(always)]
        fn shift_in(self, prev: Self) -> Self {
            unsafe {
                Sse2(_mm_or_si128(
                    _mm_slli_si128(self.0, 2),
                    _mm_srli_si128(prev.0, 14),
                ))
            }
        }
        #[inline(always)]
        fn last(self) -> u16 {
            unsafe { _mm_extract_epi16(self.0, 7) as u16 }
        }
    }

    impl ByteLanes for Sse2Bytes {
        const LANES: usize = 16;
        #[inline(always)]
        unsafe fn load(p: *const u8) -> Self {
            unsafe { Sse2Bytes(_mm_loadu_si128(p as *const __m128i)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut u8) {
            unsafe { _mm_storeu_si128(p as *mut __m128i, self.0) }
        }
        #[inline(always)]
        fn splat(v: u8) -> Self {
            unsafe { Sse2Bytes(_mm_set1_epi8(v as i8)) }
        }
        #[inline(always)]
        fn adds(self, o: Self) -> Self {
            unsafe { Sse2Bytes(_mm_adds_epu8(self.0, o.0)) }
        }
        #[inline(always)]
        fn subs(self, o: Self) -> Self {
            unsafe { Sse2Bytes(_mm_subs_epu8(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            unsafe { Sse2Bytes(_mm_min_epu8(self.0, o.0)) }
        }
        #[inline(always)]
        fn hmin(self) -> u8 {
            unsafe {
                let m = _mm_min_epu8(self.0, _mm_shuffle_epi32(self.0, 0x4e));
                let m = _mm_min_epu8(m, _mm_shuffle_epi32(m, 0xb1));
                let m = _mm_min_epu8(m, _mm_srli_epi32(m, 16));
                let m = _mm_min_epu8(m, _mm_srli_epi32(m, 8));
                _mm_cvtsi128_si32(m) as u8
            }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { Sse2Bytes(_mm_add_epi8(self.0, o.0)) }
        }
        #[inline(always)]
        fn shift_up(self, prev: Self) -> Self {
            unsafe {
                Sse2Bytes(_mm_or_si128(
                    _mm_slli_si128(self.0, 1),
                    _mm_srli_si128(prev.0, 15),
                ))
            }
        }
        #[inline(always)]
        fn shift_down(self, next: Self) -> Self {
            unsafe {
                Sse2Bytes(_mm_or_si128(
                    _mm_srli_si128(self.0, 1),
                    _mm_slli_si128(next.0, 15),
                ))
            }
        }
        #[inline(always)]
        unsafe fn xor_popcnt(a: Self, b: *const u8) -> Self {
            // SWAR bit counts within each byte (SSE2 has no byte shuffle).
            unsafe {
                let x = _mm_xor_si128(a.0, _mm_loadu_si128(b as *const __m128i));
                let m1 = _mm_set1_epi8(0x55);
                let m2 = _mm_set1_epi8(0x33);
                let m4 = _mm_set1_epi8(0x0f);
                let x = _mm_sub_epi8(x, _mm_and_si128(_mm_srli_epi16(x, 1), m1));
                let x = _mm_add_epi8(
                    _mm_and_si128(x, m2),
                    _mm_and_si128(_mm_srli_epi16(x, 2), m2),
                );
                Sse2Bytes(_mm_and_si128(_mm_add_epi8(x, _mm_srli_epi16(x, 4)), m4))
            }
        }
    }

    /// AVX2: 16 `u16` lanes.
    #[derive(Clone, Copy)]
    pub struct Avx2(__m256i);
    /// AVX2: 32 `u8` lanes.
    #[derive(Clone, Copy)]
    pub struct Avx2Bytes(__m256i);

    impl Lanes for Avx2 {
        const LANES: usize = 16;
        type Bytes = Avx2Bytes;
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
        fn min(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_min_epu16(self.0, o.0)) }
        }
        const MAX: u16 = u16::MAX;
        #[inline(always)]
        fn or(self, o: Self) -> Self {
            unsafe { Avx2(_mm256_or_si256(self.0, o.0)) }
        }
        #[inline(always)]
        fn shl(self, s: u32) -> Self {
            unsafe { Avx2(_mm256_sll_epi16(self.0, _mm_cvtsi32_si128(s as i32))) }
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
        fn widen(b: Avx2Bytes) -> (Self, Self) {
            unsafe {
                (
                    Avx2(_mm256_cvtepu8_epi16(_mm256_castsi256_si128(b.0))),
                    Avx2(_mm256_cvtepu8_epi16(_mm256_extracti128_si256(b.0, 1))),
                )
            }
        }
        #[inline(always)]
        fn lt_lanes(self, o: Self) -> u64 {
            // Signed comparison: the values are below 0x8000.
            unsafe { _mm256_movemask_epi8(_mm256_cmpgt_epi16(o.0, self.0)) as u32 as u64 }
        }
        #[inline(always)]
        fn shift_in(self, prev: Self) -> Self {
            // Low half: (prev.hi, self.lo); high half: (self.lo, self.hi).
            unsafe { Avx2(_mm256_alignr_epi8(self.0, hi_lo(prev.0, self.0), 14)) }
        }
        #[inline(always)]
        fn last(self) -> u16 {
            unsafe { _mm256_extract_epi16(self.0, 15) as u16 }
        }
    }

    impl ByteLanes for Avx2Bytes {
        const LANES: usize = 32;
        #[inline(always)]
        unsafe fn load(p: *const u8) -> Self {
            unsafe { Avx2Bytes(_mm256_loadu_si256(p as *const __m256i)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut u8) {
            unsafe { _mm256_storeu_si256(p as *mut __m256i, self.0) }
        }
        #[inline(always)]
        fn splat(v: u8) -> Self {
            unsafe { Avx2Bytes(_mm256_set1_epi8(v as i8)) }
        }
        #[inline(always)]
        fn adds(self, o: Self) -> Self {
            unsafe { Avx2Bytes(_mm256_adds_epu8(self.0, o.0)) }
        }
        #[inline(always)]
        fn subs(self, o: Self) -> Self {
            unsafe { Avx2Bytes(_mm256_subs_epu8(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            unsafe { Avx2Bytes(_mm256_min_epu8(self.0, o.0)) }
        }
        #[inline(always)]
        fn hmin(self) -> u8 {
            unsafe {
                let m = _mm_min_epu8(
                    _mm256_castsi256_si128(self.0),
                    _mm256_extracti128_si256(self.0, 1),
                );
                let m = _mm_min_epu8(m, _mm_srli_epi16(m, 8));
                // The odd bytes now hold garbage; the even bytes as u16 are the candidates.
                let m = _mm_and_si128(m, _mm_set1_epi16(0xff));
                _mm_cvtsi128_si32(_mm_minpos_epu16(m)) as u8
            }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { Avx2Bytes(_mm256_add_epi8(self.0, o.0)) }
        }
        #[inline(always)]
        fn shift_up(self, prev: Self) -> Self {
            // As `Avx2::shift_in`, by one byte.
            unsafe { Avx2Bytes(_mm256_alignr_epi8(self.0, hi_lo(prev.0, self.0), 15)) }
        }
        #[inline(always)]
        fn shift_down(self, next: Self) -> Self {
            // Each half of the result is ((self.hi, next.lo) : self) shifted by a byte.
            unsafe { Avx2Bytes(_mm256_alignr_epi8(hi_lo(self.0, next.0), self.0, 1)) }
        }
        #[inline(always)]
        fn hmin_splat(self) -> Self {
            unsafe {
                // Both halves; then the 64- and 32-bit swaps make the four dwords of each half
                // equal, so rotating the half by 2 bytes and by 1 byte finishes the minimum.
                let m = _mm256_min_epu8(self.0, _mm256_permute2x128_si256(self.0, self.0, 1));
                let m = _mm256_min_epu8(m, _mm256_shuffle_epi32(m, 0b01_00_11_10));
                let m = _mm256_min_epu8(m, _mm256_shuffle_epi32(m, 0b10_11_00_01));
                let m = _mm256_min_epu8(m, _mm256_alignr_epi8(m, m, 2));
                Avx2Bytes(_mm256_min_epu8(m, _mm256_alignr_epi8(m, m, 1)))
            }
        }
        #[inline(always)]
        unsafe fn xor_popcnt(a: Self, b: *const u8) -> Self {
            // Bit counts of both nibbles by table lookup (one byte shuffle each).
            unsafe {
                let lut = _mm256_setr_epi8(
                    0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4, 0, 1, 1, 2, 1, 2, 2, 3, 1, 2,
                    2, 3, 2, 3, 3, 4,
                );
                let low = _mm256_set1_epi8(0x0f);
                let x = _mm256_xor_si256(a.0, _mm256_loadu_si256(b as *const __m256i));
                let lo = _mm256_shuffle_epi8(lut, _mm256_and_si256(x, low));
                let hi = _mm256_shuffle_epi8(lut, _mm256_and_si256(_mm256_srli_epi16(x, 4), low));
                Avx2Bytes(_mm256_add_epi8(lo, hi))
            }
        }
    }
}

#[cfg(target_arch = "aarch64")]
pub use arm::{Neon, NeonBytes};

#[cfg(target_arch = "aarch64")]
mod arm {
    use super::{ByteLanes, Lanes};
    use std::arch::aarch64::*;

    /// NEON: 8 `u16` lanes.
    #[derive(Clone, Copy)]
    pub struct Neon(uint16x8_t);
    /// NEON: 16 `u8` lanes.
    #[derive(Clone, Copy)]
    pub struct NeonBytes(uint8x16_t);

    impl Lanes for Neon {
        const LANES: usize = 8;
        type Bytes = NeonBytes;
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
        fn min(self, o: Self) -> Self {
            unsafe { Neon(vminq_u16(self.0, o.0)) }
        }
        const MAX: u16 = u16::MAX;
        #[inline(always)]
        fn or(self, o: Self) -> Self {
            unsafe { Neon(vorrq_u16(self.0, o.0)) }
        }
        #[inline(always)]
        fn shl(self, s: u32) -> Self {
            unsafe { Neon(vshlq_u16(self.0, vdupq_n_s16(s as i16))) }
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
        fn widen(b: NeonBytes) -> (Self, Self) {
            unsafe { (Neon(vmovl_u8(vget_low_u8(b.0))), Neon(vmovl_high_u8(b.0))) }
        }
        #[inline(always)]
        fn lt_lanes(self, o: Self) -> u64 {
            unsafe {
                let lt = vcltq_u16(self.0, o.0);
                vget_lane_u64(vreinterpret_u64_u8(vmovn_u16(lt)), 0)
            }
        }
        #[inline(always)]
        fn shift_in(self, prev: Self) -> Self {
            unsafe { Neon(vextq_u16(prev.0, self.0, 7)) }
        }
        #[inline(always)]
        fn last(self) -> u16 {
            unsafe { vgetq_lane_u16(self.0, 7) }
        }
    }

    impl ByteLanes for NeonBytes {
        const LANES: usize = 16;
        #[inline(always)]
        unsafe fn load(p: *const u8) -> Self {
            unsafe { NeonBytes(vld1q_u8(p)) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut u8) {
            unsafe { vst1q_u8(p, self.0) }
        }
        #[inline(always)]
        fn splat(v: u8) -> Self {
            unsafe { NeonBytes(vdupq_n_u8(v)) }
        }
        #[inline(always)]
        fn adds(self, o: Self) -> Self {
            unsafe { NeonBytes(vqaddq_u8(self.0, o.0)) }
        }
        #[inline(always)]
        fn subs(self, o: Self) -> Self {
            unsafe { NeonBytes(vqsubq_u8(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            unsafe { NeonBytes(vminq_u8(self.0, o.0)) }
        }
        #[inline(always)]
        fn hmin(self) -> u8 {
            unsafe { vminvq_u8(self.0) }
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            unsafe { NeonBytes(vaddq_u8(self.0, o.0)) }
        }
        #[inline(always)]
        fn shift_up(self, prev: Self) -> Self {
            unsafe { NeonBytes(vextq_u8(prev.0, self.0, 15)) }
        }
        #[inline(always)]
        fn shift_down(self, next: Self) -> Self {
            unsafe { NeonBytes(vextq_u8(self.0, next.0, 1)) }
        }
        #[inline(always)]
        fn hmin_splat(self) -> Self {
            unsafe { NeonBytes(vdupq_n_u8(vminvq_u8(self.0))) }
        }
        #[inline(always)]
        unsafe fn xor_popcnt(a: Self, b: *const u8) -> Self {
            unsafe { NeonBytes(vcntq_u8(veorq_u8(a.0, vld1q_u8(b)))) }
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
            a.or(b).store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == data[i] | data[n + i]));
            for sh in [0, 1, 6, 15] {
                a.shl(sh).store(out.as_mut_ptr());
                assert!((0..n).all(|i| out[i] == data[i] << sh), "shl {sh}");
            }
            // Up to MAX, minima are exact.
            let big: Vec<u16> = (0..2 * n as u16).map(|i| V::MAX - i * 3).collect();
            let (x, y) = (V::load(big.as_ptr()), V::load(big.as_ptr().add(n)));
            x.min(y).store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == big[i].min(big[n + i])));
            assert_eq!(y.hmin(), *big[n..].iter().min().unwrap());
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
            let m = a.lt_lanes(b);
            for i in 0..n {
                let bits = (m >> (i as u32 * V::LANE_BITS)) & ((1 << V::LANE_BITS) - 1);
                assert_eq!(
                    bits,
                    if data[i] < data[n + i] {
                        (1 << V::LANE_BITS) - 1
                    } else {
                        0
                    }
                );
            }
            a.shift_in(b).store(out.as_mut_ptr());
            assert_eq!(out[0], data[2 * n - 1]);
            assert!((1..n).all(|i| out[i] == data[i - 1]));
            assert_eq!(a.last(), data[n - 1]);
            // Bytes.
            let nb = <V::Bytes as ByteLanes>::LANES;
            assert_eq!(nb, 2 * n);
            let bytes: Vec<u8> = (0..2 * nb).map(|i| ((i * 97 + 5) % 251) as u8).collect();
            let mut ob = vec![0u8; nb];
            let x = V::Bytes::load(bytes.as_ptr());
            let y = V::Bytes::load(bytes.as_ptr().add(nb));
            x.adds(y).store(ob.as_mut_ptr());
            assert!((0..nb).all(|i| ob[i] == bytes[i].saturating_add(bytes[nb + i])));
            x.subs(y).store(ob.as_mut_ptr());
            assert!((0..nb).all(|i| ob[i] == bytes[i].saturating_sub(bytes[nb + i])));
            x.min(y).store(ob.as_mut_ptr());
            assert!((0..nb).all(|i| ob[i] == bytes[i].min(bytes[nb + i])));
            x.adds(V::Bytes::splat(7)).store(ob.as_mut_ptr());
            assert!((0..nb).all(|i| ob[i] == bytes[i].saturating_add(7)));
            assert_eq!(x.hmin(), *bytes[..nb].iter().min().unwrap());
            // A minimum in the last lane, and in an odd lane, are found too.
            for pos in [nb - 1, 3] {
                let mut z = vec![200u8; nb];
                z[pos] = 17;
                assert_eq!(V::Bytes::load(z.as_ptr()).hmin(), 17);
            }
            let (lo, hi) = V::widen(x);
            lo.store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == bytes[i] as u16));
            hi.store(out.as_mut_ptr());
            assert!((0..n).all(|i| out[i] == bytes[n + i] as u16));
            x.add(y).store(ob.as_mut_ptr());
            assert!((0..nb).all(|i| ob[i] == bytes[i].wrapping_add(bytes[nb + i])));
            let w: Vec<u8> = words(7, nb).iter().map(|&v| v as u8).collect();
            for &c in &words(99, 5) {
                let a: Vec<u8> = (0..nb).map(|i| (c >> (i % 8 * 8)) as u8).collect();
                V::Bytes::xor_popcnt(V::Bytes::load(a.as_ptr()), w.as_ptr()).store(ob.as_mut_ptr());
                for i in 0..nb {
                    assert_eq!(ob[i] as u32, (a[i] ^ w[i]).count_ones(), "lane {i}");
                }
            }
            // Shifts across the chunk boundary, and the splatted minimum.
            x.shift_up(y).store(ob.as_mut_ptr());
            assert_eq!(ob[0], bytes[2 * nb - 1]);
            assert!((1..nb).all(|i| ob[i] == bytes[i - 1]), "shift_up");
            x.shift_down(y).store(ob.as_mut_ptr());
            assert_eq!(ob[nb - 1], bytes[nb]);
            assert!((0..nb - 1).all(|i| ob[i] == bytes[i + 1]), "shift_down");
            for pos in [0, 3, nb / 2 - 1, nb / 2, nb - 1] {
                let mut z = vec![200u8; nb];
                z[pos] = 17;
                z[(pos + 5) % nb] = 18;
                V::Bytes::load(z.as_ptr())
                    .hmin_splat()
                    .store(ob.as_mut_ptr());
                assert!(
                    ob.iter().all(|&v| v == 17),
                    "hmin_splat, minimum in lane {pos}"
                );
            }
            x.hmin_splat().store(ob.as_mut_ptr());
            assert!(ob.iter().all(|&v| v == x.hmin()));
            let all: Vec<u8> = (0..nb).map(|i| if i % 3 == 0 { 0xff } else { 0 }).collect();
            V::Bytes::xor_popcnt(V::Bytes::splat(0), all.as_ptr()).store(ob.as_mut_ptr());
            assert!((0..nb).all(|i| ob[i] == if i % 3 == 0 { 8 } else { 0 }));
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
            #[target_feature(enable = "avx2,popcnt")]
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
