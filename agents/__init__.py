"""cvtgym agents: SB3 training, evaluation, reports and the cvtgym CLI."""
