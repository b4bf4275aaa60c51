"""The test suite never joins a running graph: domain ids are probed before use."""
from __future__ import annotations

import socket

import pytest

from conftest import allowed_domains, domain_in_use, free_domain


def test_a_domain_with_a_participant_is_in_use_and_skipped():
    domain = 97
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:   # what a DDS participant (its second slot) holds on that domain
            sock.bind(("0.0.0.0", 7400 + 250 * domain + 10 + 2))
        except OSError:
            pytest.skip("the port is taken by something else")
        assert domain_in_use(domain)
        if not domain_in_use(domain + 1):
            assert free_domain({domain, domain + 1}) == domain + 1


def test_the_environment_variable_limits_the_domains():
    assert allowed_domains("40-42,70") == {40, 41, 42, 70}
    assert allowed_domains("") is None
    with pytest.raises(pytest.UsageError):
        allowed_domains("abc")
    assert allowed_domains("112-114") == {112, 113, 114}   # named ids may exceed 101
    assert allowed_domains("230-300") == {230, 231, 232}
    with pytest.raises(pytest.UsageError):
        allowed_domains("233-300")


def test_the_fixture_domain_is_free(ros_domain_id):
    assert not domain_in_use(ros_domain_id)


def test_a_named_range_above_101_is_used():
    allowed = allowed_domains("112-129")
    picked = {free_domain(allowed) for _ in range(40)}
    assert picked <= allowed and len(picked) > 1
