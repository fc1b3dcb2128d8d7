"""What usdsprite's local pages share (the annotator today): the door of their HTTP servers."""
