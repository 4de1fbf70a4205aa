_name_: argmax
threshold: null  # a target (a source, with direction=source) whose best score (after normalise) is below this stays unmatched; null = no threshold
direction: target  # target: each target takes its best source (accuracy over targets); source: each source takes its best target, one target may get many sources (the paper's Fig. 5; accuracy over sources)
normalise: none  # none: S as the matcher gives it (the paper's); zscore: (S - mean) / std per problem; softmax: dual softmax of those z-scores at temperature (README "A calibrated no match")
temperature: 1.0  # the softmax's temperature T (> 0; smaller is sharper); unused by none and zscore
calibration: null  # a calibration file from objm calibrate (sets threshold, normalise and temperature; leave those at their defaults); null = none
