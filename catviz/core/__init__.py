"""The leaf utilities every layer may use: errors, atomic files, digests, the path and
number checks, the progress bar, child processes, the thread policy, provenance, and the
fixed vocabularies (terrain classes, catworld topics, where the shipped files are).

None of them imports anything of catviz outside this package.
"""
