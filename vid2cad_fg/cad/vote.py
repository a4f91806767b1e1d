"""CAD selection by score-weighted vote (paper Sec. 3.2, "Selecting a CAD model")."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..core.types import CadModelRef, Detection


def vote_cad(detections: list[Detection], cad_models: list[CadModelRef], cls: str,
             use_shape_code: bool = True) -> str | None:
    """Id of the CAD with the largest summed detection score, or None without any vote.

    Each detection votes with weight = its score: through the nearest ``cad_models[].code``
    to its ``shape_code`` (among models of class ``cls`` when there are any), else through its
    ``cad_id``.
    """
    table = _table(cad_models, cls, use_shape_code)
    return _tally(detections, lambda det: _choice(table, det))


class CadVoter:
    """:func:`vote_cad` over detection lists that grow (an online track's): each
    detection's choice (its nearest code, else its ``cad_id``) is looked up once per class
    and kept, so a vote costs a sum over the detections. Holds a reference to every
    detection it has seen.

    Args:
        cad_models: the header's CAD models. use_shape_code: as in :func:`vote_cad`.
    """

    def __init__(self, cad_models: list[CadModelRef], use_shape_code: bool = True) -> None:
        self.cad_models, self.use_shape_code = cad_models, use_shape_code
        self._tables: dict[str, _CodeTable | None] = {}
        self._choices: dict[str, dict[int, tuple[Detection, str | None]]] = {}

    def choice(self, det: Detection, cls: str) -> str | None:
        """The CAD ``det`` votes for among the models of class ``cls`` (looked up once)."""
        if cls not in self._tables:
            self._tables[cls] = _table(self.cad_models, cls, self.use_shape_code)
            self._choices[cls] = {}
        known = self._choices[cls]
        entry = known.get(id(det))
        if entry is None or entry[0] is not det:
            entry = known[id(det)] = (det, _choice(self._tables[cls], det))
        return entry[1]

    def choices(self, dets: list[Detection], cls: str) -> list[str | None]:
        """:meth:`choice` of each of ``dets``, those not yet known looked up together (one
        distance computation per code length, :meth:`_CodeTable.nearest_many`)."""
        if cls not in self._tables:
            self._tables[cls] = _table(self.cad_models, cls, self.use_shape_code)
            self._choices[cls] = {}
        known, table = self._choices[cls], self._tables[cls]
        todo = [d for d in dets if (e := known.get(id(d))) is None or e[0] is not d]
        if todo:
            near = table.nearest_many([d.shape_code for d in todo]) if table is not None \
                else [None] * len(todo)
            for det, choice in zip(todo, near):
                known[id(det)] = (det, choice or det.cad_id)
        return [known[id(d)][1] for d in dets]

    def vote(self, detections: list[Detection], cls: str) -> str | None:
        """``vote_cad(detections, cad_models, cls, use_shape_code)``."""
        return _tally(detections, lambda det: self.choice(det, cls))


class RunningVote:
    """:func:`vote_class` and :meth:`CadVoter.vote` of a detection list that only grows (one
    online track's): the score sums are kept and extended by the new detections only, each
    added in the list's order as the full sums add them, so every vote is the same bit for bit
    at a cost that does not grow with the list. The CAD sums of a class start when that class
    is first asked for.

    Args:
        voter: the :class:`CadVoter` whose choices are summed.

    Attributes:
        dets: the detections summed, in order (:meth:`extend` only appends).
    """

    def __init__(self, voter: CadVoter) -> None:
        self.voter = voter
        self.dets: list[Detection] = []
        self._classes: dict[str, float] = defaultdict(float)
        self._cads: dict[str, tuple[list[int], dict[str, float]]] = {}  # cls -> ([n], sums)

    def extend(self, dets: list[Detection]) -> None:
        """Append ``dets`` (and add their scores to the class sums)."""
        votes = self._classes
        for det in dets:
            self.dets.append(det)
            votes[det.cls] += det.score

    def cls(self) -> str:
        """``vote_class(dets)``."""
        votes = self._classes
        return max(sorted(votes), key=lambda k: votes[k])

    def cad(self, cls: str) -> str | None:
        """``voter.vote(dets, cls)``."""
        done, votes = self._cads.setdefault(cls, ([0], defaultdict(float)))
        new = self.dets[done[0]:]
        for det, choice in zip(new, self.voter.choices(new, cls)):   # looked up together
            if choice is not None:
                votes[choice] += det.score
        done[0] = len(self.dets)
        return _best(votes)


def _table(cad_models: list[CadModelRef], cls: str, use_shape_code: bool) -> _CodeTable | None:
    """The codes a detection of class ``cls`` is matched against (None: no shape codes)."""
    if not use_shape_code:
        return None
    coded = [m for m in cad_models if m.code is not None]
    return _CodeTable([m for m in coded if m.cls == cls] or coded)


def _choice(table: _CodeTable | None, det: Detection) -> str | None:
    """The CAD ``det`` votes for: its nearest code's model, else its ``cad_id``."""
    choice = table.nearest(det.shape_code) if table is not None else None
    return choice or det.cad_id


def _tally(detections: list[Detection], choose) -> str | None:
    """The choice with the largest summed score (ties: alphabetical), None without any."""
    votes: dict[str, float] = defaultdict(float)
    for det in detections:
        choice = choose(det)
        if choice is not None:
            votes[choice] += det.score
    return _best(votes)


def _best(votes: dict[str, float]) -> str | None:
    """The key of the largest summed score (ties: alphabetical), None without any."""
    return max(sorted(votes), key=lambda k: votes[k]) if votes else None


def vote_class(detections: list[Detection]) -> str:
    """The class with the largest summed detection score (ties: alphabetical)."""
    votes: dict[str, float] = defaultdict(float)
    for det in detections:
        votes[det.cls] += det.score
    return max(sorted(votes), key=lambda k: votes[k])


class _CodeTable:
    """The codes of some CAD models, stacked per code length, for nearest-code lookups."""

    def __init__(self, models: list[CadModelRef]) -> None:
        by_len: dict[int, list[CadModelRef]] = defaultdict(list)
        for m in models:
            by_len[len(m.code)].append(m)
        self.ids = {n: [m.id for m in ms] for n, ms in by_len.items()}
        self.codes = {n: np.stack([m.code for m in ms])
                      for n, ms in by_len.items()}

    def nearest(self, code: np.ndarray | None) -> str | None:
        """Id of the model whose code is nearest (Euclidean) to ``code`` (D,) among those of
        its length (the first on a tie), or None without a code or a model of that length.
        The distances are computed at once; near-ties are decided by the per-model norm, so
        the choice is the one a model-by-model ``np.linalg.norm`` scan makes."""
        if code is None or len(code) not in self.codes:
            return None
        C, ids = self.codes[len(code)], self.ids[len(code)]
        diff = C - code
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        near = np.flatnonzero(d <= d.min() * (1.0 + 1e-9) + 1e-300)
        if len(near) == 1:
            return ids[int(near[0])]
        exact = [float(np.linalg.norm(diff[i])) for i in near]
        return ids[int(near[int(np.argmin(exact))])]

    def nearest_many(self, codes: list[np.ndarray | None]) -> list[str | None]:
        """:meth:`nearest` of each of ``codes`` (each (D,) or None), the distances of the
        codes of one length computed at once: the same per-row expressions (the (k, m, D)
        differences as one (k m, D) array: each row summed as :meth:`nearest` sums it), so
        the same choices; a row with a near-tie goes through :meth:`nearest`."""
        out: list[str | None] = [None] * len(codes)
        by_len: dict[int, list[int]] = defaultdict(list)
        for j, code in enumerate(codes):
            if code is not None and len(code) in self.codes:
                by_len[len(code)].append(j)
        for n, rows in by_len.items():
            C, ids = self.codes[n], self.ids[n]
            diff = C[None] - np.stack([codes[j] for j in rows])[:, None]     # (k, m, D)
            flat = diff.reshape(-1, n)
            d = np.sqrt(np.einsum("ij,ij->i", flat, flat)).reshape(len(rows), len(C))
            near = d <= d.min(axis=1, keepdims=True) * (1.0 + 1e-9) + 1e-300
            single, first = near.sum(axis=1) == 1, near.argmax(axis=1)
            for j, one, i in zip(rows, single.tolist(), first.tolist()):
                out[j] = ids[i] if one else self.nearest(codes[j])
        return out
