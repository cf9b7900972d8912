//! Symmetric block matrices written as in the thesis: give the blocks on and above the
//! diagonal, the `*` blocks below follow by symmetry, unset blocks are zero.

use std::collections::BTreeMap;

use super::error::{LmiError, Shape};
use super::expr::Expr;

/// A symmetric `n x n` grid of blocks, e.g. (C.15):
///
/// ```text
/// SymBlocks::new(4)
///     .set(0, 0, -Q).set(0, 1, acl).set(0, 2, bcl)
///     .set(1, 1, -P).set(1, 3, ccl.t())
///     .set(2, 2, -g.eye(nw)).set(2, 3, dcl.t())
///     .set(3, 3, -g.eye(nz))
/// ```
///
/// Block sizes are inferred from the blocks given; every mismatch is reported by
/// [`Problem`](super::Problem) as [`LmiError::Dimension`] naming the constraint and the
/// block (0-based `(row, col)`). A block given below the diagonal is stored as the transpose
/// at its mirror position; giving both `(i, j)` and `(j, i)` is an error.
#[derive(Debug, Clone)]
pub struct SymBlocks {
    n: usize,
    blocks: BTreeMap<(usize, usize), Expr>,
    sizes: Vec<Option<usize>>,
    misuse: Option<String>,
}

/// Where the blocks of an assembled matrix start (rows = columns, symmetric).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct BlockLayout {
    pub(crate) offsets: Vec<usize>,
}

impl BlockLayout {
    /// The block that holds entry `(row, col)`, as `block (i,j)`.
    pub(crate) fn locate(&self, row: usize, col: usize) -> String {
        let find = |k: usize| self.offsets.partition_point(|&o| o <= k).saturating_sub(1);
        format!("block ({},{})", find(row), find(col))
    }
}

impl SymBlocks {
    /// An empty `n x n` grid of blocks.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            blocks: BTreeMap::new(),
            sizes: vec![None; n],
            misuse: None,
        }
    }

    /// Sets block `(row, col)` (0-based). Below the diagonal means "the transpose goes above".
    pub fn set(mut self, row: usize, col: usize, block: impl Into<Expr>) -> Self {
        if self.misuse.is_some() {
            return self;
        }
        if row >= self.n || col >= self.n {
            self.misuse = Some(format!(
                "block ({row},{col}) is outside the {0}x{0} grid of blocks",
                self.n
            ));
            return self;
        }
        let (key, block) = if row <= col {
            ((row, col), block.into())
        } else {
            ((col, row), block.into().t())
        };
        if self.blocks.insert(key, block).is_some() {
            self.misuse = Some(format!(
                "block ({row},{col}) is given twice (directly or through its symmetric mirror)"
            ));
        }
        self
    }

    /// Fixes the size of block row/column `k` (only needed when no block in that row is set,
    /// i.e. the whole row is zero).
    pub fn size(mut self, k: usize, size: usize) -> Self {
        if k < self.n {
            self.sizes[k] = Some(size);
        } else if self.misuse.is_none() {
            self.misuse = Some(format!(
                "size given for block row {k}, outside the {0}x{0} grid",
                self.n
            ));
        }
        self
    }

    /// The assembled symmetric matrix and its block layout, or the first error.
    pub(crate) fn assemble(self, lmi: &str) -> Result<(Expr, BlockLayout), LmiError> {
        if let Some(problem) = self.misuse {
            return Err(LmiError::Blocks {
                lmi: lmi.to_owned(),
                problem,
            });
        }
        let mut sizes = self.sizes;
        // Diagonal blocks fix sizes first, so that an off-diagonal block is the one blamed.
        let diagonal_first = self
            .blocks
            .iter()
            .filter(|((i, j), _)| i == j)
            .chain(self.blocks.iter().filter(|((i, j), _)| i != j));
        for (&(i, j), block) in diagonal_first {
            let name = format!("block ({i},{j})");
            block.check_shape(lmi, &name)?;
            if let Some(at) = block.find_non_finite() {
                return Err(LmiError::NonFinite {
                    at: format!("`{lmi}`, {name}: {at}"),
                });
            }
            let got = block.shape();
            let expected = Shape::new(sizes[i].unwrap_or(got.rows), sizes[j].unwrap_or(got.cols));
            if got != expected || (i == j && !got.is_square()) {
                let side = expected.rows.max(expected.cols);
                let expected = if i == j {
                    Shape::square(side)
                } else {
                    expected
                };
                return Err(LmiError::Dimension {
                    lmi: lmi.to_owned(),
                    block: name,
                    expected,
                    got,
                });
            }
            sizes[i] = Some(got.rows);
            sizes[j] = Some(got.cols);
        }
        let mut offsets = Vec::with_capacity(self.n + 1);
        let mut total = 0;
        for (k, s) in sizes.iter().enumerate() {
            offsets.push(total);
            total += s.ok_or_else(|| LmiError::Blocks {
                lmi: lmi.to_owned(),
                problem: format!(
                    "block row {k} has no block to infer its size from (set one or call size({k}, n))"
                ),
            })?;
        }
        offsets.push(total);
        let shape = Shape::square(total);
        let mut m = Expr::zeros(total, total);
        for ((i, j), block) in self.blocks {
            if i != j {
                m = m.plus(block.clone().t().embed(shape, offsets[j], offsets[i]));
            }
            m = m.plus(block.embed(shape, offsets[i], offsets[j]));
        }
        Ok((m, BlockLayout { offsets }))
    }
}
