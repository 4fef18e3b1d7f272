"""Work over many recordings: one job per recording, fanned out here or on Ray
(:mod:`catviz.jobs.fanout`), each kept when it finishes so that a rerun resumes
(:mod:`catviz.jobs.resumable`). label, eval and export all run through it."""
