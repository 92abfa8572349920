//! sol-metrics: placeholder, filled in by its issue.
