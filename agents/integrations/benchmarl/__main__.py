"""``python -m agents.integrations.benchmarl algorithm=mappo task=mrcov/thesis_multi5``: BenchMARL's
command line with the mrcov tasks (:func:`agents.integrations.benchmarl.main`)."""

from agents.integrations.benchmarl import main

main()
