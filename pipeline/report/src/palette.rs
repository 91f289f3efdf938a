//! The report's colors, in one place: matplotlib's default category colors, `tab10`, so that
//! the pages look like the figures a lab already draws in Python, plus black for measured
//! references and a grey, lighter than `tab10`'s, for guides and baselines.

use plotters::style::RGBColor;

/// matplotlib's `tab10`, in its order: blue, orange, green, red, purple, brown, pink, grey,
/// olive, cyan.
pub(crate) const TAB10: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
pub(crate) const BLUE: RGBColor = TAB10[0];
pub(crate) const ORANGE: RGBColor = TAB10[1];
pub(crate) const GREEN: RGBColor = TAB10[2];
pub(crate) const RED: RGBColor = TAB10[3];
pub(crate) const BLACK: RGBColor = RGBColor(0, 0, 0);
pub(crate) const GREY: RGBColor = RGBColor(150, 150, 150);
