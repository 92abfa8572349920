//! sol-adapt: placeholder, filled in by its issue.
