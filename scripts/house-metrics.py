#!/usr/bin/env python3
"""The figures of issue 17's before/after table for host-trainer (and firmware-sim's
errors), measured on a checkout's sources:

    scripts/house-metrics.py [CHECKOUT]      (default: this checkout)

- the largest function (lines from its `fn` line to its closing brace, rustfmt layout);
- the largest file of host-trainer/src;
- import circles: strongly connected sets of more than one module in the graph of
  `crate::`/`super::` references between host-trainer's modules (a `mod` declaration is not
  a reference; a child naming its parent's item is);
- the places that write a masked softmax (a softmax whose unavailable actions get the
  masking logit): lines that add the masking constant to a logit;
- `TrainConfig::validate` calls on `isa train`'s path (calls of `.validate()` on a training
  configuration in host-trainer/src, excluding `ScopeConfig`'s);
- core errors turned into text in the host (`map_err(|e| err!("...{e}"))` over an isa-core
  call) and `Result<_, String>` in firmware-sim.
"""
import os
import re
import sys
from itertools import chain

root = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), ".."))
src = os.path.join(root, "host-trainer", "src")

def rust_files(d):
    for base, _, files in os.walk(d):
        for f in sorted(files):
            if f.endswith(".rs"):
                yield os.path.join(base, f)

def strip_tests(text):
    """The file without its `#[cfg(test)] mod tests { .. }` block."""
    i = text.find("#[cfg(test)]\nmod tests")
    return text if i < 0 else text[:i]

FN = re.compile(r"^(\s*)(pub(\([^)]*\))? )?(const )?(unsafe )?(extern \"C\" )?fn (\w+)")

def functions(path):
    lines = open(path).read().split("\n")
    out = []
    for i, line in enumerate(lines):
        m = FN.match(line)
        if not m:
            continue
        indent = m.group(1)
        # a declaration without a body (trait method) ends with `;`
        for j in range(i, len(lines)):
            if lines[j].rstrip().endswith(";") and "{" not in lines[j] and j == i:
                break
            if lines[j] == indent + "}" or (j == i and lines[j].rstrip().endswith("}")):
                out.append((j - i + 1, m.group(7), path, i + 1))
                break
    return out

files = list(chain(rust_files(src), rust_files(os.path.join(root, "firmware-sim", "src"))))
host_files = [f for f in files if f.startswith(src)]
fns = sorted(chain.from_iterable(functions(f) for f in host_files), reverse=True)
rel = lambda p: os.path.relpath(p, root)
print("largest functions (host-trainer/src, lines):")
for n, name, path, line in fns[:3]:
    print(f"  {n:5}  {name}  {rel(path)}:{line}")
print(f"functions over 120 lines: {sum(1 for f in fns if f[0] > 120)}")
sizes = sorted(((len(open(f).read().split(chr(10))) - 1, f) for f in host_files), reverse=True)
print("largest files (host-trainer/src, lines):")
for n, f in sizes[:3]:
    print(f"  {n:5}  {rel(f)}")
print(f"files over 900 lines: {sum(1 for n, _ in sizes if n > 900)}")

# The module graph.
def module_of(path):
    p = os.path.relpath(path, src)[:-3].split(os.sep)
    if p[-1] in ("mod", "lib", "main"):
        p = p[:-1]
    return tuple(p)

mods = {module_of(f): f for f in host_files}
def resolve(frm, parts):
    """The longest known module prefix of a path given from module `frm`."""
    if parts[0] == "crate":
        base, rest = (), parts[1:]
    else:
        base, rest = frm, parts
        while rest and rest[0] == "super":
            base, rest = base[:-1], rest[1:]
        if rest and rest[0] == "self":
            rest = rest[1:]
    best = None
    for k in range(len(rest) + 1):
        cand = base + tuple(rest[:k])
        if cand in mods:
            best = cand
    return best

edges = {m: set() for m in mods}
PATH = re.compile(r"\b((?:crate|super)(?:::\w+)+)")
USE_GROUP = re.compile(r"\buse\s+((?:crate|super)(?:::\w+)*)::\{([^}]*)\}", re.S)
for m, f in mods.items():
    text = strip_tests(open(f).read())
    text = re.sub(r"//.*", "", text)
    refs = [p.split("::") for p in PATH.findall(text)]
    for head, group in USE_GROUP.findall(text):
        for item in group.split(","):
            item = item.strip().split(" as ")[0].split("::")
            if item and item[0] and item[0] != "self":
                refs.append(head.split("::") + item)
    for parts in refs:
        t = resolve(m, parts)
        if t is not None and t != m and not (len(t) < len(m) and m[:len(t)] == t and t == ()):
            edges[m].add(t)

# Tarjan's strongly connected components.
index, low, stack, on, sccs, counter = {}, {}, [], set(), [], [0]
def strong(v):
    index[v] = low[v] = counter[0]; counter[0] += 1
    stack.append(v); on.add(v)
    for w in edges[v]:
        if w not in index:
            strong(w); low[v] = min(low[v], low[w])
        elif w in on:
            low[v] = min(low[v], index[w])
    if low[v] == index[v]:
        comp = []
        while True:
            w = stack.pop(); on.discard(w); comp.append(w)
            if w == v:
                break
        if len(comp) > 1:
            sccs.append(comp)
sys.setrecursionlimit(10000)
for v in mods:
    if v not in index:
        strong(v)
name = lambda m: "::".join(m) or "crate"
print(f"import circles: {len(sccs)}" + "".join(f"\n  {{{', '.join(sorted(map(name, c)))}}}" for c in sccs))

# Masked softmax: a logit offset by the masking constant (the host's f32/f64 code and
# isa-core's policy), counted per function.
MASK = re.compile(r"MASKED_LOGIT|1e10|MASK_LOGIT|masked_logit")
core = os.path.join(root, "isa-core", "src")
places = []
for f in chain(host_files, rust_files(core)):
    text = strip_tests(open(f).read())
    for n, name_, path, line in functions(f):
        body = "\n".join(open(f).read().split("\n")[line - 1:line - 1 + n])
        code = re.sub(r"//.*", "", body)
        if MASK.search(code) and re.search(r"\.exp\(|exp\(|exp_|softmax", code) and "#[test]" not in body:
            places.append(f"{rel(f)}:{line} {name_}")
print(f"functions that write a masked softmax: {len(places)}" + "".join(f"\n  {p}" for p in places))

vals = []
for f in host_files:
    lines = strip_tests(open(f).read()).split("\n")
    for i, line in enumerate(lines):
        code = line.split("//")[0]
        # (a ScopeConfig's check, in `isa scope`, is not one of these)
        scope_cfg = any("ScopeConfig {" in l for l in lines[max(0, i - 25):i])
        if re.search(r"\b(cfg|config|self)\.validate\(\)", code) and "scope" not in rel(f) \
                and not scope_cfg:
            vals.append(f"{rel(f)}:{i + 1}")
print(f"TrainConfig validate() calls in host-trainer/src: {len(vals)}" + "".join(f"\n  {v}" for v in vals))

texts = []
for f in host_files:
    for i, line in enumerate(strip_tests(open(f).read()).split("\n")):
        if re.search(r"map_err\(\|e\| err!\(\"[^\"]*\{e\}", line):
            texts.append(f"{rel(f)}:{i + 1}")
print(f"errors turned into text with map_err(|e| err!(..{{e}})): {len(texts)}")
sim = [f for f in files if not f.startswith(src) and "Result<" in open(f).read() and "String>" in open(f).read()]
n_sim = sum(len(re.findall(r"Result<[^;{]*,\s*String>", open(f).read())) for f in files if not f.startswith(src))
print(f"firmware-sim `Result<_, String>` signatures: {n_sim}")
