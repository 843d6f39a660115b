"""cProfile of the baselines and clean-v1 evaluation of a finished c_maze_state
run, on a copy of its workdir without the VAE checkpoint (so it retrains):
  python eval_prof.py WORKDIR COPY"""
import cProfile, pstats, shutil, time, sys
from p2v_jax import pipeline
from p2v_jax.baselines import registry
from p2v_jax.eval import clean_v1 as evaluation
from experiments.configs import nav
cfg = nav.get_config("c_maze_state"); cfg.eval.closed_loop_episodes = 0; cfg.agent.practice_episodes = 0
src, wd = sys.argv[1], sys.argv[2]; shutil.rmtree(wd, ignore_errors=True); shutil.copytree(src, wd)
shutil.rmtree(wd + "/checkpoints/vae", ignore_errors=True)
import os; [os.remove(os.path.join(wd, f)) for f in ("vae.json", "vae_embedding.npy") if os.path.exists(os.path.join(wd, f))]
print(os.listdir(wd + "/checkpoints"))
run = pipeline.load_trained(cfg, wd)
train_ds = pipeline.without_ground_truth(run.dataset)
pr = cProfile.Profile(); t = time.perf_counter(); pr.enable()
b = registry.fit_all(cfg.eval.baselines, config=cfg, dataset=run.dataset, train_dataset=train_ds, metric=run.metric, lm_params=run.lm_params, workdir=wd, mesh=None)
t1 = time.perf_counter()
res = evaluation.evaluate_run(cfg, run.dataset, run.graph, run.net, run.params, run.inputs, wd, b)
pr.disable(); t2 = time.perf_counter()
print(f"baselines {t1-t:.2f} s, eval {t2-t1:.2f} s")
pstats.Stats(pr).sort_stats("cumulative").print_stats(45)
