"""``python -m wavetele.kit.security.certs OUTDIR``: a private CA, one certificate per role, and the secure profile's configs.

The secure profile (docs/security.md) is Zenoh's own mutual TLS plus its access control:
every process holds a certificate signed by the deployment's CA whose **common name is its
role** (``router``, ``master``, ``slave``, ``netem``, ``record``, ``observer``, ``operator``),
and the router's ACL grants each common name exactly the keys its role publishes. A peer
without a certificate from this CA cannot open a link; a peer with one can only do what its
role may. This command makes the material for tests and first deployments:

    OUTDIR/ca.pem, ca.key            the CA (keep ca.key offline; it signs new members)
    OUTDIR/<role>.pem, <role>.key    each role's certificate and private key (0600)
    OUTDIR/<role>.json5              each role's Zenoh configuration (``--zenoh-config``)

Keys are ECDSA P-256 (rustls, which Zenoh uses, accepts them); certificates carry the role as
CN and as a DNS name, ``localhost``, ``127.0.0.1`` and every ``--host`` as subject names, and
are valid for ``--days``. The ``cryptography`` package is used when it is installed, else the
``openssl`` command. Production deployments would use their own PKI; the configs only need
the file paths.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["ROLES", "available_backend", "main", "make_ca", "make_cert", "make_material"]

ROLES = ("router", "master", "slave", "netem", "record", "observer", "operator")


def available_backend() -> str | None:
    """``cryptography`` if importable, else ``openssl`` if on PATH, else None."""
    try:
        import cryptography  # noqa: F401  (only probing)

        return "cryptography"
    except ImportError:
        pass
    return "openssl" if shutil.which("openssl") else None


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _split_hosts(hosts: list[str]) -> tuple[list[str], list[str]]:
    dns, ips = [], []
    for h in hosts:
        try:
            ips.append(str(ipaddress.ip_address(h)))
        except ValueError:
            dns.append(h)
    return dns, ips


# --- cryptography backend ----------------------------------------------------------------------


def _crypto_ca(out: Path, name: str, days: int) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    (out / "ca.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_private(
        out / "ca.key",
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()),
    )


def _crypto_cert(out: Path, ca_dir: Path, role: str, hosts: list[str], days: int) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    ca_cert = x509.load_pem_x509_certificate((ca_dir / "ca.pem").read_bytes())
    ca_key = serialization.load_pem_private_key((ca_dir / "ca.key").read_bytes(), password=None)
    key = ec.generate_private_key(ec.SECP256R1())
    dns, ips = _split_hosts(hosts)
    san = [x509.DNSName(d) for d in dns] + [x509.IPAddress(ipaddress.ip_address(i)) for i in ips]
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(san), critical=False)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_cert.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    (out / f"{role}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_private(
        out / f"{role}.key",
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()),
    )


# --- openssl backend ---------------------------------------------------------------------------


def _openssl(*args: str) -> None:
    r = subprocess.run(["openssl", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args[:2])} failed: {r.stderr.strip()}")


def _ossl_ca(out: Path, name: str, days: int) -> None:
    key = out / "ca.key"
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(key))
    os.chmod(key, 0o600)
    _openssl(
        "req",
        "-x509",
        "-new",
        "-key",
        str(key),
        "-out",
        str(out / "ca.pem"),
        "-days",
        str(days),
        "-subj",
        f"/CN={name}",
        "-addext",
        "basicConstraints=critical,CA:TRUE,pathlen:0",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign,digitalSignature",
    )


def _ossl_cert(out: Path, ca_dir: Path, role: str, hosts: list[str], days: int) -> None:
    key = out / f"{role}.key"
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(key))
    os.chmod(key, 0o600)
    dns, ips = _split_hosts(hosts)
    san = ",".join([f"DNS:{d}" for d in dns] + [f"IP:{i}" for i in ips])
    with tempfile.TemporaryDirectory() as tmp:
        csr, ext = Path(tmp) / "req.csr", Path(tmp) / "ext.cnf"
        _openssl("req", "-new", "-key", str(key), "-out", str(csr), "-subj", f"/CN={role}")
        ext.write_text(
            f"basicConstraints=critical,CA:FALSE\nsubjectAltName={san}\nextendedKeyUsage=serverAuth,clientAuth\n"
            "keyUsage=critical,digitalSignature\n"
        )
        _openssl(
            "x509",
            "-req",
            "-in",
            str(csr),
            "-CA",
            str(ca_dir / "ca.pem"),
            "-CAkey",
            str(ca_dir / "ca.key"),
            "-CAcreateserial",
            "-CAserial",
            str(Path(tmp) / "ca.srl"),
            "-out",
            str(out / f"{role}.pem"),
            "-days",
            str(days),
            "-sha256",
            "-extfile",
            str(ext),
        )


# --- public API --------------------------------------------------------------------------------


def _backend(name: str | None) -> str:
    chosen = name if name not in (None, "auto") else available_backend()
    if chosen is None:
        raise RuntimeError("neither the 'cryptography' package nor the 'openssl' command is available")
    return chosen


def make_ca(out: Path, *, name: str = "wavetele-ca", days: int = 30, backend: str | None = None) -> Path:
    """A self-signed CA in ``out`` (ca.pem, ca.key); returns ca.pem."""
    out.mkdir(parents=True, exist_ok=True)
    (_crypto_ca if _backend(backend) == "cryptography" else _ossl_ca)(out, name, days)
    return out / "ca.pem"


def make_cert(
    out: Path, role: str, *, ca_dir: Path | None = None, hosts: tuple[str, ...] = (), days: int = 30, backend: str | None = None
) -> Path:
    """``role``.pem/.key in ``out`` signed by the CA in ``ca_dir`` (default ``out``), CN = role; returns the .pem."""
    names = list(dict.fromkeys([role, "localhost", "127.0.0.1", *hosts]))
    (_crypto_cert if _backend(backend) == "cryptography" else _ossl_cert)(out, ca_dir or out, role, names, days)
    return out / f"{role}.pem"


def make_material(
    out: Path,
    *,
    roles: tuple[str, ...] = ROLES,
    hosts: tuple[str, ...] = (),
    days: int = 30,
    backend: str | None = None,
    ca_name: str = "wavetele-ca",
) -> dict[str, Path]:
    """CA plus one certificate per role; returns role → certificate path (and "ca")."""
    paths = {"ca": make_ca(out, name=ca_name, days=days, backend=backend)}
    for role in roles:
        paths[role] = make_cert(out, role, hosts=hosts, days=days, backend=backend)
    return paths


def main(argv: list[str] | None = None) -> int:
    from wavetele.kit.security.profile import write_profile

    p = argparse.ArgumentParser(
        prog="python -m wavetele.kit.security.certs", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("outdir", type=Path, help="folder for the CA, the certificates and the configs (created)")
    p.add_argument("--session", default="default", help="the session the ACL grants (keys wavetele/<session>/…)")
    p.add_argument("--router", default="127.0.0.1:7448", metavar="HOST:PORT", help="where the router listens (TLS)")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME_OR_IP",
        help="another name or address the router is reached by (certificate subject names), repeatable",
    )
    p.add_argument("--roles", nargs="+", default=list(ROLES), choices=ROLES, help="certificates to make (default: all)")
    p.add_argument("--days", type=int, default=30, help="validity (default 30)")
    p.add_argument("--backend", choices=("auto", "cryptography", "openssl"), default="auto")
    args = p.parse_args(argv)
    host = args.router.rsplit(":", 1)[0].strip("[]")
    try:
        make_material(args.outdir, roles=tuple(args.roles), hosts=(host, *args.host), days=args.days, backend=args.backend)
    except RuntimeError as exc:
        print(f"certs: error: {exc}", file=sys.stderr)
        return 2
    configs = write_profile(args.outdir, session=args.session, router=args.router, roles=tuple(args.roles))
    print(
        f"certs: CA and {len(args.roles)} certificates ({_backend(args.backend)}) in {args.outdir}; configs: "
        f"{', '.join(sorted(c.name for c in configs.values()))}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
