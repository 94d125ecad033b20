//! Adaptive refinement of a product grid: which nodes of the dense lattice to simulate, round
//! by round, so that every node's domain label and the boundaries between them come out as the
//! dense run's. It sees node indices, labels and the distances g1, g2; never simulations, files
//! or pictures.
//!
//! The algorithm and its guarantee are in docs/refinement.md. In short: round 0 simulates the
//! coarse sub-lattice (every `stride`-th index along each axis, and the last). A *cell*, the box
//! between neighbouring coarse nodes, is split in halves along each axis when
//! (a, c) the simulated nodes on it (its corners, and what a neighbour's refinement put on its
//! faces) do not all carry one label, or (b) a trend heads for a boundary inside it: the line
//! through one of its nodes and the nearest simulated node beyond it, along an axis, reaches
//! g = 0 within `margin` of the cell's side. A split asks only for the new nodes it needs: the
//! centre of each of its faces (edges, sides, the cell itself) that the same rules flag; the
//! others are inferred from their face, and a unit cell whose nodes disagree asks for the ones
//! it lacks. The new nodes of all split cells are the next round's batch, until no cell is
//! split. Every node never simulated then lies in cells left whole and takes their label.
//!
//! [`Refinement`] is a state machine: [`Refinement::batch`] names the nodes a round needs,
//! [`Refinement::report`] takes each node's [`Outcome`] in any order, [`Refinement::advance`]
//! plans the next round once all are in. What it asks for depends on the outcomes alone, so a
//! resumed study rebuilds it by replaying the results it has ([`Refinement::replay`]).

use crate::metrics::Domain;

/// Most axes of a refined lattice.
pub const MAX_AXES: usize = 4;

/// What became of a node: its domain, or why it has none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Label {
    Rigid,
    SemiElastic,
    Flexible,
    /// the point cannot exist (nothing ran)
    Invalid,
    /// a model the rule needs diverged
    Diverged,
    /// no verdict for another reason (a model the rule needs was not run)
    Undecided,
}

impl Label {
    /// The speed domain, for a decided node.
    pub fn domain(self) -> Option<Domain> {
        match self {
            Label::Rigid => Some(Domain::Rigid),
            Label::SemiElastic => Some(Domain::SemiElastic),
            Label::Flexible => Some(Domain::Flexible),
            Label::Invalid | Label::Diverged | Label::Undecided => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Label::Rigid => "rigid",
            Label::SemiElastic => "semi-elastic",
            Label::Flexible => "flexible",
            Label::Invalid => "invalid",
            Label::Diverged => "diverged",
            Label::Undecided => "undecided",
        }
    }

    /// Which of g1, g2 can move this label: a rigid node leaves the rigid domain only where g1
    /// turns positive; a semi-elastic or flexible node changes where either changes sign.
    fn deciding(self) -> &'static [usize] {
        match self {
            Label::Rigid => &[0],
            Label::SemiElastic | Label::Flexible => &[0, 1],
            Label::Invalid | Label::Diverged | Label::Undecided => &[],
        }
    }
}

impl From<Domain> for Label {
    fn from(d: Domain) -> Self {
        match d {
            Domain::Rigid => Label::Rigid,
            Domain::SemiElastic => Label::SemiElastic,
            Domain::Flexible => Label::Flexible,
        }
    }
}

/// One node's outcome: its label and, for a decided node, `g1 = d_RR - eps` and
/// `g2 = d_RF - eps` (NaN where unknown: a node without a verdict, a one-link arm's g2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub label: Label,
    pub g1: f64,
    pub g2: f64,
}

impl Outcome {
    /// A node without a verdict (no distances).
    pub fn without_verdict(label: Label) -> Self {
        Outcome {
            label,
            g1: f64::NAN,
            g2: f64::NAN,
        }
    }

    fn g(&self, k: usize) -> f64 {
        if k == 0 {
            self.g1
        } else {
            self.g2
        }
    }
}

/// What a refinement is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// the coarse spacing in dense-lattice steps, a power of two (1: the dense run)
    pub stride: usize,
    /// rule b: a cell is split where the trend of g through one of its nodes reaches zero within
    /// `margin` x its side (`|g| < margin x slope x side`; 0: labels alone decide)
    pub margin: f64,
}

/// The default margin: twice the smallest that finds every island of tests/refine.rs
/// (docs/refinement.md, "Choosing the margin").
pub const DEFAULT_MARGIN: f64 = 0.5;

impl Default for Settings {
    fn default() -> Self {
        Settings {
            stride: 8,
            margin: DEFAULT_MARGIN,
        }
    }
}

/// A refinement that cannot be set up, or a driver that broke its contract.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefineError {
    #[error("a refined grid has 1 to {MAX_AXES} axes, this one {0}")]
    Axes(usize),
    #[error("axis {0} of the refined grid has no values")]
    EmptyAxis(usize),
    #[error("the refined lattice has {0} points, more than {max}", max = u32::MAX)]
    TooLarge(u128),
    #[error("the refinement stride must be a power of two (1, 2, 4, 8, ...), not {0}")]
    Stride(usize),
    #[error("the refinement margin must be a number >= 0, not {0}")]
    Margin(f64),
    #[error("{found} impossible-point flags for a lattice of {nodes} nodes")]
    ImpossibleLength { found: usize, nodes: usize },
    #[error("node {node} is not in round {round}'s batch")]
    NotRequested { node: usize, round: usize },
    #[error("node {0} was reported twice")]
    Twice(usize),
    #[error("round {round} still waits for {missing} of its nodes")]
    Missing { round: usize, missing: usize },
    #[error("the refinement is not finished: round {0} is under way")]
    NotFinished(usize),
}

/// The dense lattice: node `index` has coordinates `c` with the last axis varying fastest,
/// `index = ((c0 n1 + c1) n2 + c2) n3 + c3`: the order of a product grid's points
/// (`Grid::point`, `Plan::coords`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lattice {
    axes: usize,
    /// sizes padded with 1 to [`MAX_AXES`] (a trailing axis of one value changes no index)
    n: [usize; MAX_AXES],
    /// index step of each axis
    step: [usize; MAX_AXES],
}

impl Lattice {
    pub fn new(sizes: &[usize]) -> Result<Self, RefineError> {
        if sizes.is_empty() || sizes.len() > MAX_AXES {
            return Err(RefineError::Axes(sizes.len()));
        }
        if let Some(k) = sizes.iter().position(|&s| s == 0) {
            return Err(RefineError::EmptyAxis(k));
        }
        let total: u128 = sizes.iter().map(|&s| s as u128).product();
        if total > u32::MAX as u128 {
            return Err(RefineError::TooLarge(total));
        }
        let mut n = [1; MAX_AXES];
        n[..sizes.len()].copy_from_slice(sizes);
        let mut step = [1; MAX_AXES];
        for k in (0..MAX_AXES - 1).rev() {
            step[k] = step[k + 1] * n[k + 1];
        }
        Ok(Lattice {
            axes: sizes.len(),
            n,
            step,
        })
    }

    pub fn len(&self) -> usize {
        self.step[0] * self.n[0]
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    pub fn sizes(&self) -> &[usize] {
        &self.n[..self.axes]
    }

    /// The coordinates of node `index`, one per axis.
    pub fn coords(&self, index: usize) -> Vec<usize> {
        let c = self.at(index);
        c[..self.axes].to_vec()
    }

    /// The node at `coords` (one per axis, each inside its axis).
    pub fn index(&self, coords: &[usize]) -> usize {
        coords.iter().zip(&self.step).map(|(c, s)| c * s).sum()
    }

    fn at(&self, mut index: usize) -> [usize; MAX_AXES] {
        let mut c = [0; MAX_AXES];
        for k in (0..MAX_AXES).rev() {
            c[k] = index % self.n[k];
            index /= self.n[k];
        }
        c
    }

    fn node(&self, c: &[usize; MAX_AXES]) -> usize {
        (0..MAX_AXES).map(|k| c[k] * self.step[k]).sum()
    }

    /// Every node of the box `lo..=hi`, in index order.
    fn for_each(&self, lo: &[usize; MAX_AXES], hi: &[usize; MAX_AXES], mut f: impl FnMut(usize)) {
        for a in lo[0]..=hi[0] {
            for b in lo[1]..=hi[1] {
                for c in lo[2]..=hi[2] {
                    for d in lo[3]..=hi[3] {
                        f(self.node(&[a, b, c, d]));
                    }
                }
            }
        }
    }
}

/// A box of the lattice between simulated nodes: `lo..=hi` on each axis, made at spacing
/// `stride` (a cell at the end of an axis may be shorter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Cell {
    lo: [usize; MAX_AXES],
    hi: [usize; MAX_AXES],
    stride: usize,
}

impl Cell {
    /// Longest side, in dense steps.
    fn size(&self) -> usize {
        (0..MAX_AXES)
            .map(|k| self.hi[k] - self.lo[k])
            .max()
            .unwrap_or(0)
    }

    /// Its corners (each once where a side has length 0), in index order.
    fn corners(&self, lattice: &Lattice) -> Vec<usize> {
        let mut out = vec![];
        for mask in 0..1usize << MAX_AXES {
            let c: [usize; MAX_AXES] = std::array::from_fn(|k| {
                if mask >> k & 1 == 1 {
                    self.hi[k]
                } else {
                    self.lo[k]
                }
            });
            out.push(lattice.node(&c));
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The boxes whose centres are the nodes a split adds, each with its centre: on each axis
    /// that is halved the low end, the high end or the whole side (at least one axis whole:
    /// there the centre is the middle), on the others an end. The split cell itself is one.
    fn faces(&self) -> Vec<(Cell, [usize; MAX_AXES])> {
        let half = self.stride / 2;
        let mut out = vec![];
        for code in 0..3usize.pow(MAX_AXES as u32) {
            let mut face = *self;
            let mut centre = self.lo;
            let mut spans = false;
            let mut ok = true;
            let mut rest = code;
            for k in 0..MAX_AXES {
                let choice = rest % 3;
                rest /= 3;
                let (lo, hi) = (self.lo[k], self.hi[k]);
                let halved = hi - lo > half;
                match choice {
                    0 => (face.hi[k], centre[k]) = (lo, lo),
                    1 if hi > lo => (face.lo[k], centre[k]) = (hi, hi),
                    2 if halved => {
                        spans = true;
                        centre[k] = lo + half;
                    }
                    _ => ok = false,
                }
            }
            if ok && spans {
                out.push((face, centre));
            }
        }
        out
    }

    /// The cells it splits into: each side longer than half the stride is halved.
    fn children(&self) -> Vec<Cell> {
        let half = self.stride / 2;
        let mut sides: Vec<Vec<(usize, usize)>> = vec![];
        for k in 0..MAX_AXES {
            let (lo, hi) = (self.lo[k], self.hi[k]);
            sides.push(if hi - lo > half {
                vec![(lo, lo + half), (lo + half, hi)]
            } else {
                vec![(lo, hi)]
            });
        }
        let mut out = vec![];
        for a in &sides[0] {
            for b in &sides[1] {
                for c in &sides[2] {
                    for d in &sides[3] {
                        out.push(Cell {
                            lo: [a.0, b.0, c.0, d.0],
                            hi: [a.1, b.1, c.1, d.1],
                            stride: half,
                        });
                    }
                }
            }
        }
        out
    }
}

/// Why a cell is split, or how far it is from being split.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Assessment {
    /// every node on it is simulated or impossible: nothing is left to decide
    Settled,
    /// none of its nodes is simulated (its corners are impossible points), some are possible
    Unseen,
    /// rules a and c: its simulated nodes carry more than one label
    Labels,
    /// rule b: a boundary may pass within `margin` cells (the ratio found)
    Near(f64),
    /// left whole: one label, and the margin ratio (infinite where no g applies)
    Whole(f64),
}

/// One round: the nodes it simulated, the cells it split and the smallest stride it made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Round {
    pub nodes: usize,
    pub split_cells: usize,
    pub stride: usize,
}

/// Where a node's label in [`Refined`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Simulated,
    /// from the cell that holds it, whose nodes agree
    Inferred,
    /// given as an impossible point ([`Refinement::with_impossible`])
    Impossible,
}

/// The answer of a finished refinement: every dense node's label and where it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    pub labels: Vec<Label>,
    pub source: Vec<Source>,
    /// the smallest margin ratio `min |g| / (slope x size)` over the cells left whole with a
    /// decided label: a boundary missed inside one of them lies at least this many cell sizes
    /// from every simulated node, if g is as smooth as its slope says (None: no such cell)
    pub certificate: Option<f64>,
    pub rounds: Vec<Round>,
}

/// The refinement of one lattice: see the module docs.
#[derive(Debug, Clone)]
pub struct Refinement {
    lattice: Lattice,
    settings: Settings,
    /// per dense node: its place in `outcomes`, or `u32::MAX` while never asked for
    slot: Vec<u32>,
    /// per requested node, in the order asked for: its outcome once reported
    outcomes: Vec<Option<Outcome>>,
    /// the cells not yet split that still hold nodes other than their corners
    leaves: Vec<Cell>,
    batch: Vec<usize>,
    /// of `batch`, how many are not yet reported
    waiting: usize,
    rounds: Vec<Round>,
    done: bool,
}

/// `slot` of a node never asked for, and of a node that cannot exist.
const NEVER: u32 = u32::MAX;
const IMPOSSIBLE: u32 = u32::MAX - 1;

impl Refinement {
    /// Round 0: the coarse sub-lattice of `sizes` (the last axis fastest, as the grid's points).
    pub fn new(sizes: &[usize], settings: Settings) -> Result<Self, RefineError> {
        Refinement::with_impossible(sizes, settings, &[])
    }

    /// As [`Refinement::new`], with the nodes known to be impossible points without a
    /// simulation (`impossible[node]`; empty: none). They are never asked for, keep the label
    /// [`Label::Invalid`], and bind no neighbour: a cell's label is that of its other nodes, so
    /// the edge of the possible region costs no refinement (no boundary curve runs along it).
    pub fn with_impossible(
        sizes: &[usize],
        settings: Settings,
        impossible: &[bool],
    ) -> Result<Self, RefineError> {
        let lattice = Lattice::new(sizes)?;
        if !impossible.is_empty() && impossible.len() != lattice.len() {
            return Err(RefineError::ImpossibleLength {
                found: impossible.len(),
                nodes: lattice.len(),
            });
        }
        let s = settings.stride;
        if s == 0 || !s.is_power_of_two() {
            return Err(RefineError::Stride(s));
        }
        if !(settings.margin >= 0.0 && settings.margin.is_finite()) {
            return Err(RefineError::Margin(settings.margin));
        }
        // per axis the coarse coordinates: every s-th and the last
        let coarse: Vec<Vec<usize>> = (0..MAX_AXES)
            .map(|k| {
                let n = lattice.n[k];
                let mut v: Vec<usize> = (0..n).step_by(s).collect();
                if *v.last().expect("n >= 1") != n - 1 {
                    v.push(n - 1);
                }
                v
            })
            .collect();
        let sides: Vec<Vec<(usize, usize)>> = coarse
            .iter()
            .map(|v| {
                if v.len() == 1 {
                    vec![(0, 0)]
                } else {
                    v.windows(2).map(|w| (w[0], w[1])).collect()
                }
            })
            .collect();
        let mut leaves = vec![];
        for a in &sides[0] {
            for b in &sides[1] {
                for c in &sides[2] {
                    for d in &sides[3] {
                        let cell = Cell {
                            lo: [a.0, b.0, c.0, d.0],
                            hi: [a.1, b.1, c.1, d.1],
                            stride: s,
                        };
                        if cell.size() > 1 {
                            leaves.push(cell);
                        }
                    }
                }
            }
        }
        let mut batch = vec![];
        for a in &coarse[0] {
            for b in &coarse[1] {
                for c in &coarse[2] {
                    for d in &coarse[3] {
                        batch.push(lattice.node(&[*a, *b, *c, *d]));
                    }
                }
            }
        }
        let mut slot = vec![NEVER; lattice.len()];
        for (s, _) in slot.iter_mut().zip(impossible).filter(|(_, &i)| i) {
            *s = IMPOSSIBLE;
        }
        batch.retain(|&n| slot[n] != IMPOSSIBLE);
        let mut r = Refinement {
            slot,
            lattice,
            settings,
            outcomes: vec![],
            leaves,
            batch: vec![],
            waiting: 0,
            rounds: vec![],
            done: false,
        };
        r.start_round(batch, 0, s);
        Ok(r)
    }

    /// A refinement advanced as far as the outcomes `known` has: the state of a study that
    /// stopped, rebuilt from its results. It stops at the first round with nodes `known` lacks
    /// (see [`Refinement::missing`]), or finished.
    pub fn replay(
        sizes: &[usize],
        settings: Settings,
        impossible: &[bool],
        known: impl Fn(usize) -> Option<Outcome>,
    ) -> Result<Self, RefineError> {
        let mut r = Refinement::with_impossible(sizes, settings, impossible)?;
        loop {
            for node in r.batch.clone() {
                if let Some(o) = known(node) {
                    r.report(node, o)?;
                }
            }
            if r.waiting > 0 || !r.advance()? {
                return Ok(r);
            }
        }
    }

    pub fn lattice(&self) -> &Lattice {
        &self.lattice
    }

    pub fn settings(&self) -> Settings {
        self.settings
    }

    /// The current round (0: the coarse lattice).
    pub fn round(&self) -> usize {
        self.rounds.len() - 1
    }

    /// The nodes the current round simulates, ascending, each once (empty once finished).
    pub fn batch(&self) -> &[usize] {
        if self.done {
            &[]
        } else {
            &self.batch
        }
    }

    /// Of the current batch, the nodes not yet reported, ascending.
    pub fn missing(&self) -> Vec<usize> {
        self.batch()
            .iter()
            .copied()
            .filter(|&n| self.outcome(n).is_none())
            .collect()
    }

    /// Whether every round is done: [`Refinement::finish`] may be called.
    pub fn is_finished(&self) -> bool {
        self.done
    }

    /// The reported outcome of a node (None: not simulated, or not yet reported).
    pub fn outcome(&self, node: usize) -> Option<Outcome> {
        let s = *self.slot.get(node)?;
        if s == NEVER || s == IMPOSSIBLE {
            return None;
        }
        self.outcomes[s as usize]
    }

    /// Nodes asked for so far, all rounds together (the current one included).
    pub fn requested(&self) -> usize {
        self.outcomes.len()
    }

    /// Take the outcome of a node of the current batch (in any order).
    pub fn report(&mut self, node: usize, outcome: Outcome) -> Result<(), RefineError> {
        let round = self.round();
        if self.done || self.batch.binary_search(&node).is_err() {
            return Err(RefineError::NotRequested { node, round });
        }
        let s = self.slot[node] as usize;
        if self.outcomes[s].is_some() {
            return Err(RefineError::Twice(node));
        }
        self.outcomes[s] = Some(outcome);
        self.waiting -= 1;
        Ok(())
    }

    /// Once the whole batch is reported: split the cells the rules flag and make their new
    /// nodes the next batch. Ok(false) when nothing is left to simulate (finished).
    pub fn advance(&mut self) -> Result<bool, RefineError> {
        if self.done {
            return Ok(false);
        }
        if self.waiting > 0 {
            return Err(RefineError::Missing {
                round: self.round(),
                missing: self.waiting,
            });
        }
        loop {
            let mut kept = Vec::with_capacity(self.leaves.len());
            let mut new_nodes = vec![];
            let mut split = 0;
            let mut finest = usize::MAX;
            for cell in &self.leaves {
                match self.assess(cell) {
                    Assessment::Whole(_) => kept.push(*cell),
                    Assessment::Settled => {}
                    Assessment::Labels | Assessment::Unseen | Assessment::Near(_) => {
                        split += 1;
                        if cell.size() <= 1 {
                            // a unit cell with nodes inferred from its faces: they are needed
                            finest = 1;
                            for c in cell.corners(&self.lattice) {
                                if self.slot[c] == NEVER {
                                    new_nodes.push(c);
                                }
                            }
                            kept.push(*cell);
                            continue;
                        }
                        for (face, centre) in cell.faces() {
                            let c = self.lattice.node(&centre);
                            if self.slot[c] == NEVER
                                && !matches!(self.assess(&face), Assessment::Whole(_))
                            {
                                new_nodes.push(c);
                            }
                        }
                        for child in cell.children() {
                            finest = finest.min(child.stride);
                            kept.push(child);
                        }
                    }
                }
            }
            self.leaves = kept;
            if split == 0 {
                self.done = true;
                return Ok(false);
            }
            new_nodes.sort_unstable();
            new_nodes.dedup();
            if !new_nodes.is_empty() {
                self.start_round(new_nodes, split, finest);
                return Ok(true);
            }
            // the split cells' nodes were all simulated already: judge their halves now
        }
    }

    fn start_round(&mut self, batch: Vec<usize>, split_cells: usize, stride: usize) {
        for &node in &batch {
            self.slot[node] = self.outcomes.len() as u32;
            self.outcomes.push(None);
        }
        self.waiting = batch.len();
        self.rounds.push(Round {
            nodes: batch.len(),
            split_cells,
            stride,
        });
        self.batch = batch;
    }

    /// Every dense node's label (inferred ones from the cell that holds them), the certificate
    /// and the rounds.
    pub fn finish(&self) -> Result<Refined, RefineError> {
        if !self.done {
            return Err(RefineError::NotFinished(self.round()));
        }
        let len = self.lattice.len();
        let mut labels: Vec<Option<Label>> = vec![None; len];
        let mut source = vec![Source::Inferred; len];
        for (node, &s) in self.slot.iter().enumerate() {
            if s == IMPOSSIBLE {
                labels[node] = Some(Label::Invalid);
                source[node] = Source::Impossible;
            } else if s != NEVER {
                labels[node] = self.outcomes[s as usize].map(|o| o.label);
                source[node] = Source::Simulated;
            }
        }
        let mut certificate: Option<f64> = None;
        for cell in &self.leaves {
            let Assessment::Whole(ratio) = self.assess(cell) else {
                unreachable!("a finished refinement has only whole cells");
            };
            if ratio.is_finite() {
                certificate = Some(certificate.map_or(ratio, |c| c.min(ratio)));
            }
            let mut label = None;
            self.lattice.for_each(&cell.lo, &cell.hi, |n| {
                label = label.or(self.outcome(n).map(|o| o.label));
            });
            self.lattice.for_each(&cell.lo, &cell.hi, |n| {
                if self.slot[n] == NEVER {
                    labels[n] = label;
                }
            });
        }
        let labels = labels
            .into_iter()
            .map(|l| l.expect("every node is simulated or inside a whole cell"))
            .collect();
        Ok(Refined {
            labels,
            source,
            certificate,
            rounds: self.rounds.clone(),
        })
    }

    /// Rules a, b and c for one cell (docs/refinement.md).
    fn assess(&self, cell: &Cell) -> Assessment {
        // a and c: every simulated node on the cell (its corners, and what a neighbour's
        // refinement put on its faces) must carry the corners' label
        let mut label = None;
        let mut on_nodes = vec![];
        let (mut mixed, mut open) = (false, false);
        self.lattice
            .for_each(&cell.lo, &cell.hi, |n| match self.slot[n] {
                NEVER => open = true,
                IMPOSSIBLE => {}
                s => {
                    let o = self.outcomes[s as usize].expect("a finished round is reported");
                    match label {
                        None => label = Some(o.label),
                        Some(l) if l != o.label => mixed = true,
                        _ => {}
                    }
                    on_nodes.push(n);
                }
            });
        if !open {
            return Assessment::Settled;
        }
        if mixed {
            return Assessment::Labels;
        }
        let Some(label) = label else {
            return Assessment::Unseen;
        };
        let deciding = label.deciding();
        if deciding.is_empty() {
            return Assessment::Whole(f64::INFINITY);
        }
        let ratio = self.trend_ratio(cell, &on_nodes, deciding);
        if ratio < self.settings.margin {
            Assessment::Near(ratio)
        } else {
            Assessment::Whole(ratio)
        }
    }

    /// Rule b: along each axis, the line through a simulated node of the cell and the nearest
    /// simulated node outside it, extended into the cell: where g heads for zero, the distance
    /// at which it gets there over the cell's side (1: at the far side). The smallest over the
    /// cell's nodes, axes and deciding g (infinite where no trend heads for zero).
    fn trend_ratio(&self, cell: &Cell, on_nodes: &[usize], deciding: &[usize]) -> f64 {
        let mut ratio = f64::INFINITY;
        let reach = 2 * self.settings.stride;
        for &a in on_nodes {
            let ca = self.lattice.at(a);
            let oa = self.outcome(a).expect("simulated");
            for k in 0..self.lattice.axes {
                let side = cell.hi[k] - cell.lo[k];
                if side == 0 {
                    continue;
                }
                let outward: isize = if ca[k] == cell.lo[k] {
                    -1
                } else if ca[k] == cell.hi[k] {
                    1
                } else {
                    continue;
                };
                for &gk in deciding {
                    let ga = oa.g(gk);
                    if !ga.is_finite() {
                        continue;
                    }
                    let mut c = ca;
                    for j in 1..=reach {
                        let x = ca[k] as isize + outward * j as isize;
                        if x < 0 || x >= self.lattice.n[k] as isize {
                            break;
                        }
                        c[k] = x as usize;
                        let Some(gb) = self.outcome(self.lattice.node(&c)).map(|o| o.g(gk)) else {
                            continue;
                        };
                        if !gb.is_finite() {
                            continue;
                        }
                        // change of g per step into the cell
                        let slope = (ga - gb) / j as f64;
                        if ga == 0.0 {
                            ratio = 0.0;
                        } else if ga * slope < 0.0 {
                            ratio = ratio.min(ga.abs() / (slope.abs() * side as f64));
                        }
                        break;
                    }
                }
            }
        }
        ratio
    }
}
