"""Neural networks and their weights: one architecture per file, weights described as data
(``registry``), and ``builder``, the one call that makes a card or a user's file a ready runner."""
