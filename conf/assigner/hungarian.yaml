_name_: hungarian
threshold: null  # pairs scoring below this (after normalise) are never matched; null = no threshold
normalise: none  # none: S as the matcher gives it (the paper's); zscore: (S - mean) / std per problem; softmax: dual softmax of those z-scores at temperature (README "A calibrated no match")
temperature: 1.0  # the softmax's temperature T (> 0; smaller is sharper); unused by none and zscore
calibration: null  # a calibration file from objm calibrate (sets threshold, normalise and temperature; leave those at their defaults); null = none
objective: pairs  # with a threshold — pairs: the most allowed pairs, then the highest total (never drops a pair above it); margin: the highest total of S - threshold (a target is left unmatched rather than re-routed to a worse source)
