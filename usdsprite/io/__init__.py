"""How usdsprite touches files and the process's output, apart from any file format:
``atomic`` (outputs renamed into place once complete), ``locks`` (the per-sequence writer
lock), ``capture`` (what C and C++ libraries print, captured or dropped)."""
