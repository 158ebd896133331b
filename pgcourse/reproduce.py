"""Checking a stored result against a live re-run, on the reader's machine as on ours.

The book plots results that take minutes to compute from files written by the scripts in
``benchmarks/``, and every chapter re-runs one seed and compares it with the file, so a figure
can never show what an older version of the code did. Training is seeded end to end, so on the
machine that wrote the file the re-run agrees with it to the file's last digit. On another
machine it need not: another vector unit or BLAS rounds the last bit of a float differently, and
after a few hundred gradient steps an RL run follows another path, as a run with another seed
would.

So the script that writes a file also writes the *numerics fingerprint* of its machine beside it
(``FILE.numerics``): a hash of the exact bits a small, fixed network computes in a few Adam steps.
A check then means one of two things:

* the same fingerprint (or the same numbers): the live run must equal the stored one, and a
  difference means the file is out of date;
* another fingerprint (or none): the live run is one more sample of the same experiment, and how
  well it does (the mean of its value over the later half of the run) must lie within the range of
  the stored seeds, widened by that range (at least a tenth of the values' size) on either side.
  That still fails when the code has changed what it learns, which is what the check is for; it is
  weak where the stored seeds are few or the run is short (a prefix of a few thousand steps), and
  exact only on a machine that rounds as the writer's did.
"""

import hashlib
import pathlib

import numpy as np
import torch


def numerics_fingerprint():
    """A short hash of how this machine rounds the arithmetic the algorithms do.

    A seeded 64-64 tanh network (float32, one thread, as every training run here) takes
    four Adam steps (batches of 1 to 2,048) on a squared error and a log-softmax loss; the hash is taken over the bits
    of its parameters, with a float64 numpy product beside it. Pinning MKL to another code path
    (``MKL_CBWR=AVX2`` on an AVX-512 machine) changes both this hash and a 30,000-step VPG run;
    pinning torch's own kernels (``ATEN_CPU_CAPABILITY=avx2``) changes neither.
    """
    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        torch.set_num_threads(1)
        try:
            net = torch.nn.Sequential(torch.nn.Linear(4, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64),
                                      torch.nn.Tanh(), torch.nn.Linear(64, 2))
            optimiser = torch.optim.Adam(net.parameters(), lr=1e-2)
            for batch in (1, 37, 500, 2048):  # the kernels a BLAS picks depend on the sizes
                inputs, targets = torch.randn(batch, 4), torch.randn(batch, 2)
                out = net(inputs)
                loss = (out - targets).pow(2).mean() - torch.log_softmax(out, dim=1)[:, 0].mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            bits = b"".join(p.detach().numpy().tobytes() for p in net.parameters())
        finally:
            torch.set_num_threads(threads)
    matrix = np.random.default_rng(0).standard_normal((64, 64))
    bits += (matrix @ matrix).tobytes()
    return hashlib.sha256(bits).hexdigest()[:16]


def _numerics_file(csv):
    csv = pathlib.Path(csv)
    return csv.with_name(csv.name + ".numerics")


def record_numerics(csv):
    """Write this machine's fingerprint beside ``csv``: call it when writing the file."""
    _numerics_file(csv).write_text(numerics_fingerprint() + "\n")


def forget_numerics(csv):
    """Remove the fingerprint beside ``csv`` (if any): for a file that now holds rows from elsewhere."""
    _numerics_file(csv).unlink(missing_ok=True)


def written_here(csv):
    """Whether ``csv`` was written on a machine that rounds as this one does."""
    stored = _numerics_file(csv)
    return stored.exists() and stored.read_text().strip() == numerics_fingerprint()


def refresh_numerics(csv, kept_old_rows):
    """After rewriting ``csv``: record this machine's fingerprint if it vouches for every row (no
    row of the old file was kept, or the old file was written here too), else remove it.  Returns
    whether the fingerprint was recorded."""
    if not kept_old_rows or written_here(csv):
        record_numerics(csv)
        return True
    forget_numerics(csv)
    return False


def later_half_mean(run, column):
    """The mean of ``column`` over the later half of a run's rows: how well it does, less noisy
    than its last row."""
    values = run[column].to_numpy(float)
    return float(np.nanmean(values[len(values) // 2:]))


def check_rerun(csv, what, live, runs, seed, columns, *, rerun, rtol=1e-8, atol=0.0):
    """Compare a live re-run with the stored copy of the same run; raise if the file is out of date.

    Args:
        csv: the stored file (its fingerprint is read from beside it).
        what: the run in words, for the message ("VPG lr=0.1, seed 0").
        live: the rows of the live run (a DataFrame with ``columns``).
        runs: the stored rows of every seed of the same experiment (a ``seed`` column), each seed's
            rows covering what the live run covers.
        seed: the seed of the live run.
        columns: the columns compared; the last one is the value whose spread counts.
        rerun: the command that rewrites the file.
        rtol, atol: how close "equal" is (the file's rounding).

    Returns ``"exact"`` when the numbers agree, and ``"within the stored seeds"`` when this machine
    rounds differently and the mean of the value over the later half of the live run lies within
    the range of the same mean over the stored seeds, widened on either side by that range or by a
    tenth of the values' size, whichever is larger.
    """
    stored = runs[runs["seed"] == seed]
    if len(live) == len(stored) and np.allclose(stored[columns].to_numpy(float), live[columns].to_numpy(float),
                                                rtol=rtol, atol=atol, equal_nan=True):
        return "exact"
    if written_here(csv):
        raise RuntimeError(f"{pathlib.Path(csv).name} is out of date for {what}: rerun {rerun}")
    value = later_half_mean(live, columns[-1])
    spread = np.array([later_half_mean(run, columns[-1]) for _, run in runs.groupby("seed")])
    low, high = np.nanmin(spread), np.nanmax(spread)
    # a few seeds may agree closely by chance: widen by at least a tenth of the values' size
    margin = max(high - low, 0.1 * max(abs(low), abs(high)))
    if not low - margin <= value <= high + margin:
        raise RuntimeError(
            f"{pathlib.Path(csv).name}: {what} has a mean {columns[-1]} of {value:.4g} over its later half on "
            f"this machine, outside the range of the {len(spread)} stored seeds, [{low:.4g}, {high:.4g}], "
            f"widened by {margin:.3g} on either side. This machine rounds floats differently from the one that "
            f"wrote the file, so an exact match is not expected, but the code no longer learns what it did: "
            f"rerun {rerun}")
    return "within the stored seeds"


def check_prefix(csv, what, fresh, runs, seed, columns, *, rerun, rtol, atol=0.0):
    """:func:`check_rerun` for a live run that is the first rows of longer stored ones: each seed's
    stored rows are cut to the length of ``fresh``."""
    return check_rerun(csv, what, fresh.reset_index(drop=True), runs.groupby("seed").head(len(fresh)), seed,
                       columns, rerun=rerun, rtol=rtol, atol=atol)
