//! Which value marks the floor in a mask that navcam reads.
//!
//! navcam's masks are **floor white** (255 floor, 0 other: `navcam sim dataset`, `navcam
//! segment`). The thesis drew its masks the other way round: "the floor place segmentation in
//! black and the other categories in white" (its section 4.3, figure 4.14). A mask of the wrong
//! polarity reads as its own negative: open floor as a wall and the walls as floor.
//!
//! [`MaskPolarity::Auto`] tells the two apart by the mask's **top and bottom tenths**: a camera
//! looking ahead over the floor sees walls, furniture and doorways at the top of its view and the
//! floor before the robot at the bottom, so in a floor-white mask the top tenth is darker than the
//! bottom tenth, and in a floor-black one lighter. A mask whose top tenth is whiter than its
//! bottom tenth (by over 5 % of their pixels) is floor-black and is inverted; where the two are
//! as white as each other (a wall filling the view, or open floor in both), the top tenth alone
//! decides: mostly white there, floor black. On the product's rig the floor's share of the top
//! tenth is at most 15 % (8,400 masks of test-v2, test-v3, fit-v1 and big-v1), but a steep, wide
//! camera sees floor there too (1.2 m up, pitched 35 deg, 70 deg wide: up to 73 %, over half in 5
//! of 2,000 masks); the two-tenths rule reads all of those, and their negatives, right (the top
//! tenth alone misread those 5). A mask with no floor at all (Blocked) is read right either
//! way; one that is floor from top to bottom would be read as no floor, which makes the robot
//! stop rather than move.

//! [`MaskPolarity::apply`] inverts in place, with no allocation; `navcam eval` decides once per
//! data set ([`MaskPolarity::vote`]) and `navcam classify` per mask.

use crate::image::Gray;

/// Which value marks the floor in the masks read (`--floor` of `navcam eval`, `classify` and
/// `segment --truth`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MaskPolarity {
    /// Told by the mask's top and bottom tenths (the top whiter: floor black).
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

    /// The polarity `mask` is read with: `Auto` resolved by its top and bottom tenths, the
    /// others as they are.
    pub fn resolve(self, mask: &Gray) -> MaskPolarity {
        match self {
            MaskPolarity::Auto if looks_floor_black(mask) => MaskPolarity::Black,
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
            black += usize::from(looks_floor_black(m));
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

/// Whether `mask` looks floor black: its top tenth (at least one row) whiter (>= 128) than its
/// bottom tenth by over 5 % of their pixels, or, the two about as white, its top tenth over half
/// white.
fn looks_floor_black(mask: &Gray) -> bool {
    let (w, h) = mask.size();
    if w == 0 || h == 0 {
        return false;
    }
    let rows = h.div_ceil(10);
    let white = |range: std::ops::Range<usize>| -> f64 {
        let n: usize = range
            .map(|y| mask.row(y).iter().filter(|&&v| v >= 128).count())
            .sum();
        n as f64 / (rows * w) as f64
    };
    let (top, bottom) = (white(0..rows), white(h - rows..h));
    if (top - bottom).abs() > 0.05 {
        top > bottom
    } else {
        top > 0.5
    }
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
    fn floor_reaching_the_top_is_told_by_the_bottom() {
        // A steep, wide camera down an open hall: floor over most of the top tenth too, a wall
        // strip at the very top. The top tenth alone would call it floor black.
        let mut hall = Gray::filled(40, 30, 255);
        hall.row_mut(0)[..].fill(0);
        hall.row_mut(1)[..10].fill(0);
        let mut m = hall.clone();
        assert_eq!(MaskPolarity::Auto.apply(&mut m), MaskPolarity::White);
        assert_eq!(m, hall);
        let mut m = negative(&hall);
        assert_eq!(MaskPolarity::Auto.apply(&mut m), MaskPolarity::Black);
        assert_eq!(m, hall);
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
