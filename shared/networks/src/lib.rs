//! sol-networks: placeholder, filled in by its issue.
