import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
def flat(d, pre=""):
  out = {}
  for k, v in d.items():
    if isinstance(v, dict): out.update(flat(v, pre + k + "."))
    elif isinstance(v, (int, float)) and not isinstance(v, bool): out[pre + k] = v
  return out
fa, fb = flat(a), flat(b)
skip = ("timings", "seconds", "peak_rss", "compile", "wall", "_s")
diff = {k: (fa[k], fb[k]) for k in fa if k in fb and fa[k] != fb[k] and not any(s in k for s in skip)}
print("numeric keys compared", sum(1 for k in fa if k in fb and not any(s in k for s in skip)), "differ:", json.dumps(diff, indent=0)[:3000])
