import csv, glob, os, sys
old, new = sys.argv[1], sys.argv[2]
cols = None
worst = {}
for f in sorted(glob.glob(old + '/*.csv')):
    n = os.path.basename(f)
    a = list(csv.reader(open(f))); b = list(csv.reader(open(os.path.join(new, n))))
    cols = a[0]; assert a[0] == b[0] and len(a) == len(b), n
    A = [[float(x) for x in r] for r in a[1:]]; B = [[float(x) for x in r] for r in b[1:]]
    line = []
    for i, c in enumerate(cols):
        va = [r[i] for r in A]; vb = [r[i] for r in B]
        rng = max(va) - min(va)
        d = max(abs(x - y) for x, y in zip(va, vb))
        rel = d / rng if rng > 0 else (0.0 if d == 0 else float('inf'))
        line.append(f"{c}={d:.2e}({rel:.1e})")
        w = worst.get(c, (0, 0, ''))
        if rel > w[1]: worst[c] = (d, rel, n)
        elif c not in worst: worst[c] = (d, rel, n)
    print(n, ' '.join(line[1:]))
print()
print("worst per column over all configs: max abs diff, relative to the column's range, config")
for c in cols:
    d, rel, n = worst[c]
    print(f"  {c:13s} {d:.3e}  {rel:.2e}  {n}")
