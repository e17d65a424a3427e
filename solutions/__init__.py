"""Reference implementation of everything students write in the lessons (instructor side)."""
