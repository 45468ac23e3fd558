//! A matcher that counts its matches and tells a callback, for progress on long logs.

use flatsam_factors::scan_match::{MatchResult, PreparedScan, ScanMatchError, ScanMatcher};
use flatsam_factors::Pose2;
use std::sync::atomic::{AtomicUsize, Ordering};

/// `inner`, telling `on_match` the number of matches made so far after each one (from whichever
/// thread made it: the counts are told in no particular order, the results are `inner`'s own).
pub struct CountedMatcher<'a> {
    inner: &'a dyn ScanMatcher,
    count: AtomicUsize,
    on_match: &'a (dyn Fn(usize) + Sync),
}

impl<'a> CountedMatcher<'a> {
    /// Count `inner`'s matches into `on_match`.
    pub fn new(inner: &'a dyn ScanMatcher, on_match: &'a (dyn Fn(usize) + Sync)) -> Self {
        CountedMatcher {
            inner,
            count: AtomicUsize::new(0),
            on_match,
        }
    }

    fn counted(&self) {
        let n = self.count.fetch_add(1, Ordering::Relaxed) + 1;
        (self.on_match)(n);
    }

    /// The matches made so far.
    pub fn count(&self) -> usize {
        self.count.load(Ordering::Relaxed)
    }
}

impl ScanMatcher for CountedMatcher<'_> {
    fn match_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        let r = self.inner.match_scans(reference, current, initial);
        self.counted();
        r
    }

    fn refine_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        let r = self.inner.refine_scans(reference, current, initial);
        self.counted();
        r
    }
}
