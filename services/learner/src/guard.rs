//! The rollback guard: weights are published only when they predict recent held-out samples
//! at least as well as the weights the controllers have and as the golden sample.
//!
//! Every `HOLD_OUT_EVERY`-th sample that passes the learner's gates is kept out of the RLS
//! update and goes into a ring of the `HOLDOUT` most recent ones instead. Before each publish
//! the candidate (the RLS weights now), the last published ("good") weights and the golden
//! weights are scored on that ring; the candidate is published when it predicts no worse than
//! the golden weights and at most `GOOD_MARGIN` worse than the good ones. So bad data that slipped through the gates (a stall, an
//! external load, sensor outliers) can drive the RLS astray, but never the controllers: weights
//! that predict worse are not published, and when the golden sample predicts better than the
//! good weights, the learner falls back to it (and restarts its RLS from it).

use lomonet::{Lmn, LocalRls};
use shm_types::MAX_FEATURES;

/// One sample in this many is held out.
pub const HOLD_OUT_EVERY: u64 = 5;
/// Held-out samples kept (the most recent 15–25 s of motion at 100 Hz: about one leveling
/// stroke and back, so both directions are scored; 5 s let a candidate that fits one direction
/// only pass).
pub const HOLDOUT: usize = 300;
/// Samples needed before any verdict. Fewer is noise; more keeps the controllers on the golden
/// weights for longer at start-up, and measured, the power-mode arm then runs so far off during
/// the approach that its adapted model ends worse (50: 2.0 % model RMSE against 1.4 % at 25);
/// 50 did lower the first stroke's height error (3.0 against 4.4 cm).
pub const MIN_HELD_OUT: usize = 25;
/// A candidate may score this much worse than the good weights and still be published: on
/// the held-out samples the two are within noise of each other, and without a margin about
/// half of all candidates were refused (boom: 283 of 477), leaving the controllers on older
/// weights. Against the golden weights there is no margin.
pub const GOOD_MARGIN: f64 = 0.10;

/// What to publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The candidate predicts no worse than the golden and about as well as the good weights.
    Publish,
    /// The candidate predicts worse: keep what the controllers have.
    Keep,
    /// The golden weights predict better than the good ones: publish them.
    FallBack,
    /// Not enough held-out samples yet.
    Wait,
}

/// Counts of verdicts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GuardCounts {
    /// Candidates published.
    pub published: u64,
    /// Candidates refused.
    pub kept: u64,
    /// Fallbacks to the golden weights.
    pub fallbacks: u64,
}

/// RMS prediction errors of the last verdict [% of full deflection].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Scores {
    /// The RLS weights.
    pub candidate: f64,
    /// The last published weights.
    pub good: f64,
    /// The golden-sample weights.
    pub golden: f64,
}

/// The guard of one cylinder (allocation free after construction).
pub struct RollbackGuard {
    golden: Lmn,
    good: Lmn,
    x: [[f64; MAX_FEATURES]; HOLDOUT],
    u: [f64; HOLDOUT],
    /// The golden weights' squared error of each held-out sample, computed once on entry (the
    /// golden weights never change).
    golden_e2: [f64; HOLDOUT],
    len: usize,
    head: usize,
    seen: u64,
    counts: GuardCounts,
    scores: Scores,
}

impl RollbackGuard {
    /// A guard whose golden and good weights are `model`'s.
    pub fn new(model: &Lmn) -> Self {
        RollbackGuard {
            golden: model.clone(),
            good: model.clone(),
            x: [[0.0; MAX_FEATURES]; HOLDOUT],
            u: [0.0; HOLDOUT],
            golden_e2: [0.0; HOLDOUT],
            len: 0,
            head: 0,
            seen: 0,
            counts: GuardCounts::default(),
            scores: Scores::default(),
        }
    }

    /// Offers a gated sample; returns true when it is held out (the caller must then not learn
    /// from it).
    pub fn offer(&mut self, x: &[f64], u: f64) -> bool {
        self.seen += 1;
        if !self.seen.is_multiple_of(HOLD_OUT_EVERY) {
            return false;
        }
        let n = x.len().min(MAX_FEATURES);
        self.x[self.head][..n].copy_from_slice(&x[..n]);
        self.u[self.head] = u;
        let e = self.golden.predict(&x[..n]) - u;
        self.golden_e2[self.head] = e * e;
        self.head = (self.head + 1) % HOLDOUT;
        self.len = (self.len + 1).min(HOLDOUT);
        true
    }

    fn rms(&self, f: impl Fn(&[f64]) -> f64, n: usize) -> f64 {
        let ss: f64 = (0..self.len)
            .map(|i| {
                let e = f(&self.x[i][..n]) - self.u[i];
                e * e
            })
            .sum();
        (ss / self.len.max(1) as f64).sqrt()
    }

    /// Judges the candidate `rls`; on [`Verdict::Publish`] the candidate becomes the good
    /// weights, on [`Verdict::FallBack`] the golden ones do and `rls` restarts from them.
    pub fn judge(&mut self, rls: &mut LocalRls) -> Verdict {
        if self.len < MIN_HELD_OUT {
            return Verdict::Wait;
        }
        let n = self.golden.n_features();
        let candidate = self.rms(|x| rls.predict(x), n);
        let good = self.rms(|x| self.good.predict(x), n);
        let golden = (self.golden_e2[..self.len].iter().sum::<f64>() / self.len as f64).sqrt();
        self.scores = Scores {
            candidate,
            good,
            golden,
        };
        if candidate.is_finite()
            && candidate <= good * (1.0 + GOOD_MARGIN)
            && candidate <= golden
            && self.good.set_weights(rls.weights()).is_ok()
        {
            self.counts.published += 1;
            return Verdict::Publish;
        }
        if golden < good {
            // The weights the controllers have went wrong: back to the golden sample.
            let _ = self.good.set_weights(self.golden.weights());
            rls.reset(&self.golden);
            self.counts.fallbacks += 1;
            return Verdict::FallBack;
        }
        self.counts.kept += 1;
        Verdict::Keep
    }

    /// Counts `w` (e.g. resumed from a checkpoint) as the weights the controllers have.
    pub fn set_good(&mut self, w: &[f64]) -> Result<(), lomonet::LmnError> {
        self.good.set_weights(w)
    }

    /// The weights the controllers should have (the last published or fallen back to).
    pub fn good_weights(&self) -> &[f64] {
        self.good.weights()
    }

    /// Verdict counts.
    pub fn counts(&self) -> GuardCounts {
        self.counts
    }

    /// The scores of the last verdict.
    pub fn scores(&self) -> Scores {
        self.scores
    }
}
