_name_: argmax
threshold: null  # a target (a source, with direction=source) whose best score is below this stays unmatched; null = no threshold
direction: target  # target: each target takes its best source (accuracy over targets); source: each source takes its best target, one target may get many sources (the paper's Fig. 5; accuracy over sources)
