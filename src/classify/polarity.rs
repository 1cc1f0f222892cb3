//! Which value marks the floor in a mask that navcam reads.
//!
//! navcam's masks are **floor white** (255 floor, 0 other: `navcam sim dataset`, `navcam
//! segment`). The thesis drew its masks the other way round: "the floor place segmentation in
//! black and the other categories in white" (its section 4.3, figure 4.14). A mask of the wrong
//! polarity reads as its own negative: open floor as a wall and the walls as floor.
//!
//! [`MaskPolarity::Auto`] tells the two apart by the mask's **top tenth**: a camera looking
//! ahead over the floor sees walls, furniture and doorways there, almost never floor (the
//! product's rig looks 25 deg down with a 48 deg vertical field, so its top row meets the floor
//! ~54 m away; on the 8,400 masks of test-v2, test-v3, fit-v1 and big-v1 the floor's share of the
//! top tenth is at most 15 %). So the majority value of the top tenth is "not floor": a mask
//! whose top tenth is mostly white is floor-black and is inverted. A mask with no floor at all
//! (a wall filling the view, Blocked) is read right either way; only a mask whose floor fills
//! its top tenth (a camera looking down at an empty floor) would be misread, as no floor, which
//! makes the robot stop rather than move.
//!
//! [`MaskPolarity::apply`] inverts in place, with no allocation; `navcam eval` decides once per
//! data set ([`MaskPolarity::vote`]) and `navcam classify` per mask.

use crate::image::Gray;

/// Which value marks the floor in the masks read (`--floor` of `navcam eval`, `classify` and
/// `segment --truth`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MaskPolarity {
    /// Told by the mask's top tenth (mostly white there: floor black).
    #[default]
    Auto,
    /// Floor white (>= 128), the rest black: navcam's masks.
    White,
    /// Floor black, the rest white: the thesis's masks (its figure 4.14).
    Black,
}

impl MaskPolarity {
    pub const ALL: [MaskPolarity; 3] =
        [MaskPolarity::Auto, MaskPolarity::White, MaskPolarity::Black];

    pub fn name(self) -> &'static str {
        match self {
            MaskPolarity::Auto => "auto",
            MaskPolarity::White => "white",
            MaskPolarity::Black => "black",
        }
    }

    /// The polarity `mask` is read with: `Auto` resolved by its top tenth, the others as they
    /// are.
    pub fn resolve(self, mask: &Gray) -> MaskPolarity {
        match self {
            MaskPolarity::Auto if top_is_white(mask) => MaskPolarity::Black,
            MaskPolarity::Auto => MaskPolarity::White,
            other => other,
        }
    }

    /// Makes `mask` floor white in place (inverting a floor-black one); returns the polarity it
    /// was read with (`Auto` resolved).
    pub fn apply(self, mask: &mut Gray) -> MaskPolarity {
        let resolved = self.resolve(mask);
        if resolved == MaskPolarity::Black {
            mask.data_mut().iter_mut().for_each(|v| *v = 255 - *v);
        }
        resolved
    }

    /// `Auto` resolved once for a set of masks by majority (ties: white, navcam's own); the
    /// others as they are. Returns the polarity and how many of `masks` voted for it.
    pub fn vote<'a>(
        self,
        masks: impl IntoIterator<Item = &'a Gray>,
    ) -> (MaskPolarity, usize, usize) {
        let (mut black, mut n) = (0, 0);
        for m in masks {
            n += 1;
            black += usize::from(top_is_white(m));
        }
        match self {
            MaskPolarity::Auto if black * 2 > n => (MaskPolarity::Black, black, n),
            MaskPolarity::Auto => (MaskPolarity::White, n - black, n),
            other => (other, n, n),
        }
    }
}

impl std::str::FromStr for MaskPolarity {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MaskPolarity::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                format!("unknown floor value {s:?}; expected auto, white (navcam's masks) or black (the thesis's)")
            })
    }
}

impl std::fmt::Display for MaskPolarity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether over half the pixels of `mask`'s top tenth (at least one row) are white (>= 128).
fn top_is_white(mask: &Gray) -> bool {
    let (w, h) = mask.size();
    if w == 0 || h == 0 {
        return false;
    }
    let rows = h.div_ceil(10);
    let white: usize = (0..rows)
        .map(|y| mask.row(y).iter().filter(|&&v| v >= 128).count())
        .sum();
    white * 2 > rows * w
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 40x30 floor-white mask: floor in the lower half, with a box standing on it.
    fn corridor() -> Gray {
        let mut m = Gray::new(40, 30);
        for y in 15..30 {
            m.row_mut(y).fill(255);
        }
        for y in 10..22 {
            m.row_mut(y)[25..32].fill(0);
        }
        m
    }

    fn negative(m: &Gray) -> Gray {
        let mut n = m.clone();
        n.data_mut().iter_mut().for_each(|v| *v = 255 - *v);
        n
    }

    #[test]
    fn auto_reads_a_floor_black_mask_as_its_negative() {
        let white = corridor();
        let mut black = negative(&white);
        assert_eq!(MaskPolarity::Auto.apply(&mut black), MaskPolarity::Black);
        assert_eq!(black, white);
        let mut same = white.clone();
        assert_eq!(MaskPolarity::Auto.apply(&mut same), MaskPolarity::White);
        assert_eq!(same, white);
    }

    #[test]
    fn explicit_polarities_override_the_guess() {
        let white = corridor();
        let mut m = white.clone();
        assert_eq!(MaskPolarity::Black.apply(&mut m), MaskPolarity::Black);
        assert_eq!(m, negative(&white));
        let mut m = negative(&white);
        assert_eq!(MaskPolarity::White.apply(&mut m), MaskPolarity::White);
        assert_eq!(m, negative(&white));
    }

    #[test]
    fn masks_without_floor_read_as_no_floor_in_either_polarity() {
        // A wall filling the view: all black in navcam's masks, all white in the thesis's.
        let mut navcam = Gray::new(10, 10);
        let mut thesis = negative(&navcam);
        MaskPolarity::Auto.apply(&mut navcam);
        MaskPolarity::Auto.apply(&mut thesis);
        assert!(navcam.data().iter().chain(thesis.data()).all(|&v| v == 0));
    }

    #[test]
    fn a_set_is_decided_by_majority() {
        let white = corridor();
        let black = negative(&white);
        let set = [black.clone(), black.clone(), white.clone()];
        assert_eq!(MaskPolarity::Auto.vote(&set), (MaskPolarity::Black, 2, 3));
        assert_eq!(
            MaskPolarity::Auto.vote([&white, &black]),
            (MaskPolarity::White, 1, 2)
        );
        assert_eq!(MaskPolarity::White.vote(&set), (MaskPolarity::White, 3, 3));
        assert_eq!(
            MaskPolarity::Auto.vote(std::iter::empty()),
            (MaskPolarity::White, 0, 0)
        );
    }

    #[test]
    fn parses_names_in_any_case() {
        assert_eq!("Black".parse::<MaskPolarity>(), Ok(MaskPolarity::Black));
        assert_eq!("auto".parse::<MaskPolarity>(), Ok(MaskPolarity::Auto));
        let err = "grey".parse::<MaskPolarity>().unwrap_err();
        assert!(err.contains("grey") && err.contains("thesis"), "{err}");
    }
}
