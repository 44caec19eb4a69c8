//! Optimal assignment of rows to columns by weight (Kuhn-Munkres, from `pathfinding`): rows
//! and columns may differ in number, and a pair of weight 0 counts as unassigned.

use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;

/// The pairs (row, column) of the assignment with the largest total weight, each weight > 0;
/// `weights` is `rows x cols`, row-major.
pub fn maximise(rows: usize, cols: usize, weights: &[i64]) -> Vec<(usize, usize)> {
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    // The solver wants no more rows than columns.
    let transposed = rows > cols;
    let (r, c) = if transposed {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let at = |i: usize, j: usize| {
        if transposed {
            weights[j * cols + i]
        } else {
            weights[i * cols + j]
        }
    };
    let m = Matrix::from_fn(r, c, |(i, j)| at(i, j));
    let (_, picks) = kuhn_munkres(&m);
    picks
        .into_iter()
        .enumerate()
        .filter(|&(i, j)| at(i, j) > 0)
        .map(|(i, j)| if transposed { (j, i) } else { (i, j) })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_total_wins_over_the_greedy_pick_in_either_shape() {
        // Greedy takes (0,0)=9 and leaves (1,1)=1; the optimum is (0,1)+(1,0) = 8+8.
        let w = [9, 8, 8, 1];
        let mut p = maximise(2, 2, &w);
        p.sort();
        assert_eq!(p, [(0, 1), (1, 0)]);
        // Three rows, two columns: one row stays unassigned; zero weights are not pairs.
        let w = [0, 5, 7, 0, 0, 0];
        let mut p = maximise(3, 2, &w);
        p.sort();
        assert_eq!(p, [(0, 1), (1, 0)]);
        assert!(maximise(0, 3, &[]).is_empty());
        assert!(maximise(1, 1, &[0]).is_empty());
    }
}
