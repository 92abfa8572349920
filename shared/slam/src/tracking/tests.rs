//! Tracker tests on real data.
