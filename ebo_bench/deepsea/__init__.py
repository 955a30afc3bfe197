"""bsuite's DeepSea experiment: its analysis (``analysis``: the solve criterion on bsuite's
logging schedule, the per-size deadline and the score) and its figure (``figure``)."""
