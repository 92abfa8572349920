//! ORB features: pyramid, FAST, orientation, steered BRIEF, matching.
