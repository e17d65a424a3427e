"""Course build, release and grading (instructor side); never released to students."""
