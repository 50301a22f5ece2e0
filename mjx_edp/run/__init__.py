"""The run layer, below training (`mjx_edp.train`) and evaluation (`mjx_edp.eval`), which both
import it and never each other's internals for it: a run's config (`config.RunConfig`), the
objects it resolves to (`setup`: agent, env, evaluation sampler, dataset), its state
(`state.TrainState`), its directory (`rundir`), checkpoints (`checkpoint`), run info
(`runinfo`) and metric sinks (`sinks`)."""
