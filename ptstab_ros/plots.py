# SPDX-License-Identifier: Apache-2.0
"""Figures: a run (||x||, u, gamma_bar) and the paper's Figures 1-3."""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ['plot_run', 'plot_delta', 'plot_responses', 'plot_song', 'plot_margin']


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _floor(v: np.ndarray) -> np.ndarray:
    return np.maximum(v, 1e-300)


def plot_run(path: str, t, x, u, gamma_bar_t, gamma_bar, *, T: float | None = None,
             T_c: float | None = None, U=None, u_max: float | None = None, title: str = '') -> str:
    """||x(t)|| (log), u(t) with the bound, gamma_bar(t) (log) in three panels."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].semilogy(t, _floor(np.linalg.norm(x, axis=1)), lw=1.2)
    ax[0].set_ylabel('||x(t)||')
    u = np.atleast_2d(np.asarray(u).T).T
    for i in range(u.shape[1]):
        ax[1].plot(t, u[:, i], lw=1.0, label=f'u{i + 1}')
    if U is not None:
        U = np.atleast_2d(np.asarray(U).T).T
        for i in range(U.shape[1]):
            ax[1].plot(t, U[:, i], lw=0.8, ls='--', alpha=0.7, label=f'U{i + 1} (unsaturated)')
    if u_max is not None:
        for s in (-1, 1):
            ax[1].axhline(s * u_max, color='k', lw=0.6, ls=':')
        ax[1].set_ylim(-1.6 * u_max, 1.6 * u_max)
    ax[1].set_ylabel('u(t)')
    ax[1].legend(loc='upper right', fontsize=8)
    ax[2].semilogy(gamma_bar_t, gamma_bar, lw=1.2)
    ax[2].set_ylabel('gamma_bar(t)')
    ax[2].set_xlabel('t [s]')
    for a in ax:
        for val, name in ((T, 'T'), (T_c, 'T_c')):
            if val is not None:
                a.axvline(val, color='r' if name == 'T' else 'orange', lw=0.8, ls='--')
        a.grid(True, which='both', alpha=0.3)
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_delta(path: str, gammas, delta, f, delta_c: float) -> str:
    """Figure 1: delta(gamma), f(gamma) and delta_c."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogx(gammas, delta, label="delta(gamma) = lambda_max(2n gamma P' P^-1)")
    ax.semilogx(gammas, f, ls='--', label='f(gamma) = min(delta_c, delta-bar_c)')
    ax.axhline(delta_c, color='k', ls=':', label=f'delta_c = {delta_c:.4f}')
    ax.set_xlabel('gamma')
    ax.legend(fontsize=8)
    ax.grid(True, which='both', alpha=0.3)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.12, top=0.97)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_responses(path: str, runs: Sequence, labels: Sequence[str], ylabel_u: str = '|u(t)|',
                   title: str = '', key: str = 'u') -> str:
    """Figure 2 / 3: ||x(t)|| and the input magnitude for several runs."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6.5), sharex=False)
    for run, label in zip(runs, labels):
        ax[0].semilogy(run.t, _floor(np.linalg.norm(run.x, axis=1)), lw=1.1, label=label)
        sig = run.u if key == 'u' else run.U
        ax[1].semilogy(run.t, _floor(np.max(np.abs(sig), axis=1)), lw=1.0, label=label)
    top = max(float(np.max(np.linalg.norm(run.x, axis=1))) for run in runs)
    ax[0].set_ylim(1e-30, 10.0 * top)
    ax[1].set_ylim(1e-30, 10.0)
    ax[1].axhline(1.0, color='k', lw=0.7, ls=':')
    ax[0].set_ylabel('||x(t)||')
    ax[1].set_ylabel(ylabel_u)
    ax[1].set_xlabel('t [s]')
    for a in ax:
        a.grid(True, which='both', alpha=0.3)
        a.legend(fontsize=8)
    if title:
        ax[0].set_title(title)
    # Fixed margins instead of tight_layout, which measured every tick label twice (half the
    # cost of a figure).
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.08, top=0.95, hspace=0.22)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_song(path: str, runs: Sequence, labels: Sequence[str]) -> str:
    return plot_responses(path, runs, labels, ylabel_u='|U2(t)| (unconstrained)',
                          title='Song et al. 2017 (Appendix C)', key='U')


def plot_margin(path: str, runs: Sequence, optimal: Sequence, *, epsilon: float, u_max: float,
                title: str = '') -> str:
    """
    `ptstab margin`: ||x(t)||/||x(0)|| of runs (label, t, x, T') and time-optimal inputs.

    optimal: (label, TimeOptimal) pairs, drawn as the piecewise-constant input of the LP.
    """
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6.5))
    for (label, t, x, T), color in zip(runs, ('C0', 'C1', 'C2', 'C3')):
        ax[0].semilogy(t, _floor(np.linalg.norm(x, axis=1) / np.linalg.norm(x[0])), lw=1.1,
                       color=color, label=label)
        ax[0].axvline(T, color=color, lw=0.7, ls='--')
    ax[0].axhline(epsilon, color='k', lw=0.7, ls=':', label=f'epsilon = {epsilon:g}')
    ax[0].set_ylim(max(1e-30, epsilon * 1e-6), 10.0)
    ax[0].set_ylabel('||x(t)|| / ||x(0)||')
    ax[0].set_xlabel('t [s]')
    for (label, opt), color in zip(optimal, ('C2', 'C3')):
        edges = np.arange(opt.steps + 1) * opt.h
        for i in range(opt.u.shape[1]):
            ax[1].stairs(
                opt.u[:, i],
                edges,
                lw=1.0,
                color=color,
                label=f'{label}: T in [{opt.lower:.4g}, {opt.upper:.4g}]' if i == 0 else None,
            )
    for s in (-1, 1):
        ax[1].axhline(s * u_max, color='k', lw=0.6, ls=':')
    ax[1].set_ylim(-1.3 * u_max, 1.3 * u_max)
    ax[1].set_ylabel('time-optimal u(t)')
    ax[1].set_xlabel('t [s]')
    for a in ax:
        a.grid(True, which='both', alpha=0.3)
        a.legend(fontsize=8, loc='upper right')
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
