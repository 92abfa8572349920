//! sol-ipc: placeholder, filled in by its issue.
