//! A frame's regions packed side by side into fewer detector runs. Each run has a fixed cost
//! besides its pixels (`regions.run_overhead_px`), so regions of about one height share a
//! canvas: their tensors left to right, a gutter of padding between them, as tall as the
//! tallest. A region joins a canvas only where the pixels it adds there (the gutter, and the
//! padding under it when it is shorter) cost less than a run of its own.

use super::PlannedRegion;
use crate::api::Box2;
use crate::detect::TensorShape;

/// One detector run: its tensor and, for each region in it, the region's index and the column
/// where the region's tensor starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Run {
    pub tensor: TensorShape,
    pub slots: Vec<(usize, usize)>,
}

/// How canvases are built.
#[derive(Debug, Clone, Copy)]
pub struct PackLimits {
    /// Padding columns between two regions (the detector's stride: a multiple of it keeps every
    /// region on the stride grid).
    pub gutter: usize,
    /// Most pixels a region may add to a canvas (a run's fixed cost in pixels; 0: never packed).
    pub max_added_px: usize,
    /// Widest canvas.
    pub max_width: usize,
    /// Most tensor pixels of all runs together (the frame's pixel cap): no region joins a
    /// canvas past it.
    pub max_total_px: usize,
}

/// The canvases for `regions`, in the order of their first region; `alone(i)` keeps region `i`
/// in a run of its own. Every region is in exactly one canvas.
pub fn pack(
    regions: &[PlannedRegion],
    alone: impl Fn(usize) -> bool,
    lim: &PackLimits,
) -> Vec<Run> {
    let mut order: Vec<usize> = (0..regions.len()).collect();
    // Tallest first, so a region only ever pads below itself; ties by index for determinism.
    order.sort_by_key(|&i| (std::cmp::Reverse(regions[i].tensor.height), i));
    let mut canvases: Vec<Run> = Vec::new();
    let mut total: usize = regions.iter().map(|r| r.pixels()).sum();
    for i in order {
        let t = regions[i].tensor;
        let fits = |c: &Run| {
            let width = c.tensor.width + lim.gutter + t.width;
            let added = c.tensor.height * (lim.gutter + t.width) - t.pixels();
            (width <= lim.max_width
                && added <= lim.max_added_px
                && total + added <= lim.max_total_px)
                .then_some(added)
        };
        let best = if alone(i) {
            None
        } else {
            canvases
                .iter()
                .enumerate()
                .filter(|(_, c)| !alone(c.slots[0].0))
                .filter_map(|(k, c)| fits(c).map(|added| (added, k)))
                .min()
        };
        match best {
            Some((added, k)) => {
                total += added;
                let c = &mut canvases[k];
                let x = c.tensor.width + lim.gutter;
                c.slots.push((i, x));
                c.tensor.width = x + t.width;
            }
            None => canvases.push(Run {
                tensor: t,
                slots: vec![(i, 0)],
            }),
        }
    }
    for c in &mut canvases {
        c.slots.sort_by_key(|s| s.1);
    }
    canvases.sort_by_key(|c| c.slots.iter().map(|s| s.0).min());
    canvases
}

impl Run {
    /// The slot (index into `slots`) a box found on this canvas belongs to: the one whose
    /// region's tensor holds the box's centre, with the box clipped to that tensor and in its
    /// own pixels. None for a box centred in a gutter or with less than half its width inside
    /// its region (it spans two).
    pub fn slot_of(&self, b: &Box2, regions: &[PlannedRegion]) -> Option<(usize, Box2)> {
        let cx = 0.5 * (b.x1 + b.x2);
        let k = self.slots.iter().position(|&(i, x)| {
            let x = x as f32;
            cx >= x && cx < x + regions[i].tensor.width as f32
        })?;
        let (i, x) = self.slots[k];
        let t = regions[i].tensor;
        let x = x as f32;
        let local = Box2::new(
            (b.x1 - x).max(0.0),
            b.y1.max(0.0),
            (b.x2 - x).min(t.width as f32),
            b.y2.min(t.height as f32),
        );
        (local.width() >= 0.5 * b.width() && local.height() > 0.0).then_some((k, local))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn region(x0: u32, w: u32, h: u32) -> PlannedRegion {
        PlannedRegion::new(x0, 0, x0 + w, h, 1.0, 32)
    }

    const LIMITS: PackLimits = PackLimits {
        gutter: 32,
        max_added_px: 8192,
        max_width: 1248,
        max_total_px: 2_000_000,
    };

    /// 000017's five regions, worked by hand: the 192 px tall one would pad 14,336-26,624
    /// pixels under any other, so it runs alone; the four others share one 1088 x 128 canvas
    /// (4,096 px of gutter for each 128 px tall one, 7,168 for the 96 px one with its padding).
    #[test]
    fn regions_of_one_height_share_a_run_a_taller_one_runs_alone() {
        let regions = [
            region(0, 64, 192),
            region(100, 96, 96),
            region(200, 128, 128),
            region(400, 320, 128),
            region(800, 448, 128),
        ];
        let canvases = pack(&regions, |_| false, &LIMITS);
        assert_eq!(
            canvases,
            vec![
                Run {
                    tensor: TensorShape {
                        width: 64,
                        height: 192
                    },
                    slots: vec![(0, 0)],
                },
                Run {
                    tensor: TensorShape {
                        width: 1088,
                        height: 128
                    },
                    slots: vec![(2, 0), (3, 160), (4, 512), (1, 992)],
                },
            ]
        );
        // Never packed, or kept alone: one run each.
        let off = PackLimits {
            max_added_px: 0,
            ..LIMITS
        };
        assert_eq!(pack(&regions, |_| false, &off).len(), 5);
        assert_eq!(pack(&regions, |i| i == 3, &LIMITS).len(), 3);
        // Too wide for one canvas: 448 + 32 + 448 + 32 + 448 > 1248.
        let wide = [
            region(0, 448, 128),
            region(0, 448, 128),
            region(0, 448, 128),
        ];
        assert_eq!(pack(&wide, |_| false, &LIMITS).len(), 2);
        // The frame's cap: the five regions hold 136,192 pixels, and the joins add 4,096,
        // 4,096 and 7,168. Under a cap of 145,000 the first two fit (144,384) and the third
        // would pass it (151,552): the 96 x 96 one runs alone.
        let capped = PackLimits {
            max_total_px: 145_000,
            ..LIMITS
        };
        let runs = pack(&regions, |_| false, &capped);
        assert_eq!(runs.len(), 3, "{runs:?}");
        assert_eq!(runs[1].slots, vec![(1, 0)]);
        assert_eq!(runs[2].slots, vec![(2, 0), (3, 160), (4, 512)]);
    }

    /// A box is read back by its centre, clipped to its region's tensor; one centred in a
    /// gutter or mostly in the neighbour is no one's.
    #[test]
    fn boxes_are_read_back_into_the_region_under_their_centre() {
        let regions = [region(0, 128, 128), region(300, 320, 128)];
        let canvases = pack(&regions, |_| false, &LIMITS);
        let [c] = &canvases[..] else {
            panic!("one canvas: {canvases:?}")
        };
        assert_eq!(c.slots, vec![(0, 0), (1, 160)]);
        // Slot k holds region k here.
        let back = |x1, x2| c.slot_of(&Box2::new(x1, 10.0, x2, 50.0), &regions);
        assert_eq!(
            back(10.0, 40.0),
            Some((0, Box2::new(10.0, 10.0, 40.0, 50.0)))
        );
        assert_eq!(
            back(170.0, 210.0),
            Some((1, Box2::new(10.0, 10.0, 50.0, 50.0)))
        );
        // Reaching 12 px into the gutter (128-160): clipped at the region's edge.
        assert_eq!(
            back(100.0, 140.0),
            Some((0, Box2::new(100.0, 10.0, 128.0, 50.0)))
        );
        // Centred in the gutter.
        assert_eq!(back(130.0, 150.0), None);
        // Centred in region 1 but reaching far past both its edges.
        assert_eq!(back(-200.0, 840.0), None);
    }
}
