"""Gaussian streams (dynamics.streams) against their definition: a one-term stream is its seed's draws, the
sequential draws are the block ones, a stream's record is standard normal and a sampler's step (analysis.streams)
moves it by its correlation; a gust record from a stream keeps the spectrum's variance exactly and has uniform
phases; bad streams refused."""
import math

import numpy as np
import pytest
from scipy.stats import kstest, uniform

from analysis.streams import moved_stream
from dynamics.errors import InputError, WindError
from dynamics.streams import StreamGenerator, check_noise_seed, check_stream, noise_generator, noise_normals
from dynamics.wind import Turbulence, turbulent_wind


def test_a_one_term_stream_is_its_seeds_noise_and_the_sub_stream_its_seed_sequences():
    assert np.array_equal(noise_normals(((5, 1.0),), 50), np.random.default_rng(5).standard_normal(50))
    assert np.array_equal(noise_normals(((5, 1.0),), 50, (1,)),
                          np.random.default_rng(np.random.SeedSequence([5, 1])).standard_normal(50))
    assert np.array_equal(noise_normals(5, 50), np.random.default_rng(5).standard_normal(50))
    assert isinstance(noise_generator(5), np.random.Generator)


def test_drawn_one_at_a_time_a_stream_gives_its_block_of_normals():
    stream = ((3, 0.6), (4, 0.8))
    generator = StreamGenerator(stream, (1,))
    drawn = [generator.normal(0.0, 0.25) for _ in range(40)]
    assert drawn == [0.0 + 0.25 * z for z in noise_normals(stream, 40, (1,))]


def test_a_streams_record_is_standard_normal_and_a_step_moves_it_by_its_correlation():
    rng, stream, rho, count = np.random.default_rng(0), ((11, 1.0),), 0.8, 200_000
    for _ in range(30):
        stream = moved_stream(stream, rho, int(rng.integers(2**31)))
    record, moved = noise_normals(stream, count), noise_normals(moved_stream(stream, rho, 99), count)
    error = 4.0 / math.sqrt(count)  # four standard errors
    assert abs(record.mean()) < error and abs(record.var() - 1.0) < 4.0 * math.sqrt(2.0 / count)
    assert abs(np.corrcoef(record, moved)[0, 1] - rho) < error


def test_a_gust_record_from_a_stream_has_the_spectrums_variance_and_moves_by_small_steps():
    turbulence, record_s = Turbulence(), 600.0
    by_seed = turbulent_wind(8.0, turbulence, record_s, seed=3, record_s=record_s)
    stream = ((3, 0.6), (17, 0.8))
    by_stream = turbulent_wind(8.0, turbulence, record_s, seed=stream, record_s=record_s)
    near = turbulent_wind(8.0, turbulence, record_s, seed=moved_stream(stream, 0.995, 5), record_s=record_s)
    gusts = [w.speed_m_s - 8.0 for w in (by_seed, by_stream, near)]  # the whole record: one period
    # every phase gives the spectrum's variance over the whole record (Parseval): the stream's record as the seed's
    assert gusts[1].var() == pytest.approx(gusts[0].var(), rel=1e-9)
    assert not np.allclose(gusts[0], gusts[1]) and np.corrcoef(gusts[1], gusts[2])[0, 1] > 0.95
    # the stream's phases, read back from the record's spectrum, are uniform (Kolmogorov-Smirnov at 1 %)
    phases = np.angle(np.fft.rfft(gusts[1]))[1:(gusts[1].size - 1) // 2 + 1]
    assert kstest(phases, uniform(loc=-math.pi, scale=2 * math.pi).cdf).pvalue > 0.01


@pytest.mark.parametrize("seed", [[], [(1, 0.5)], [(-1, 1.0)], [(1.5, 1.0)], [(1, math.nan)], [(True, 1.0)], [[1]],
                                  [(1, 0.6), (1, 0.8)]])
def test_a_bad_stream_is_refused_by_name(seed):
    with pytest.raises(InputError, match=r"seed \[-\]: a stream"):
        check_stream(seed)
    with pytest.raises(WindError, match="seed"):
        turbulent_wind(5.0, Turbulence(), 10.0, seed=seed)


def test_a_noise_seed_is_a_whole_number_or_a_stream():
    assert check_noise_seed(np.int64(7)) == 7 and check_noise_seed([[7, 1.0]]) == ((7, 1.0),)
    for bad in (-1, 1.5, "1", True):
        with pytest.raises(InputError, match=r"seed \[-\]: a whole number ≥ 0 or a stream"):
            check_noise_seed(bad)
