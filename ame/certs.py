"""``ame certs``: a private CA, per-host TLS certificates, users and Zenoh configs.

Writes into one folder (default ``secrets/``, ignored by git)::

    ca.pem, ca.key                 the certificate authority (keep ca.key off the hosts)
    <host>.pem, <host>.key         one certificate per host, CN = host name, for both
                                   TLS server and client use (mutual TLS)
    users.txt                      ``user:password`` lines: the router's dictionary_file
    router-zenoh.json5             the router's Zenoh config: TLS listener with mTLS,
                                   user/password dictionary and the access-control list
    <host>-zenoh.json5             each host's Zenoh config: TLS client certificate,
                                   its user and password

Default hosts: ``mapping`` (runs the router), ``camera``, ``haptic`` and ``tool``
(operator tools such as ``ame status``). Each certificate names ``localhost``,
``127.0.0.1`` and the host name; ``--san mapping=10.0.0.1,mapper.lan`` adds more
(the router's certificate must name the address the other hosts dial).

An existing CA, key or password is reused, so running the command again (say with
one more ``--san``) keeps the other hosts' files valid; ``--force`` starts over.
Keys are ECDSA P-256 in PKCS#8 PEM. The ``cryptography`` package is used when it
is installed, otherwise the ``openssl`` command.

The ACL comes from ``deploy/three-hosts/secure/acl.json5`` unless ``--acl`` names
another file; see docs/deploy.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path

from common.config import read_json5

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ACL = REPO_ROOT / "deploy" / "three-hosts" / "secure" / "acl.json5"
DEFAULT_HOSTS = ("mapping", "camera", "haptic", "tool")
ROUTER_HOST = "mapping"


# --------------------------------------------------------------------------- backends


def _split_sans(names: list[str]) -> tuple[list[str], list[str]]:
    dns, ips = [], []
    for n in names:
        try:
            ipaddress.ip_address(n)
            ips.append(n)
        except ValueError:
            dns.append(n)
    return dns, ips


class CryptographyBackend:
    """Certificates through the ``cryptography`` package."""

    name = "cryptography"

    def __init__(self):
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

        self.x509, self.hashes, self.ser, self.ec = x509, hashes, serialization, ec
        self.EKU, self.NameOID = ExtendedKeyUsageOID, NameOID

    def _key(self, path: Path):
        if path.exists():
            return self.ser.load_pem_private_key(path.read_bytes(), password=None)
        key = self.ec.generate_private_key(self.ec.SECP256R1())
        _write_private(
            path,
            key.private_bytes(
                self.ser.Encoding.PEM, self.ser.PrivateFormat.PKCS8, self.ser.NoEncryption()
            ),
        )
        return key

    def _name(self, cn: str):
        return self.x509.Name(
            [
                self.x509.NameAttribute(self.NameOID.ORGANIZATION_NAME, "AME"),
                self.x509.NameAttribute(self.NameOID.COMMON_NAME, cn),
            ]
        )

    def _builder(self, subject, issuer, pub, days: int):
        now = dt.datetime.now(dt.timezone.utc)
        return (
            self.x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(issuer)
            .public_key(pub)
            .serial_number(self.x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=days))
        )

    def make_ca(self, key_path: Path, cert_path: Path, days: int) -> None:
        key = self._key(key_path)
        name = self._name("AME CA")
        x = self.x509
        cert = (
            self._builder(name, name, key.public_key(), days)
            .add_extension(x.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x.KeyUsage(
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
            .add_extension(x.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, self.hashes.SHA256())
        )
        cert_path.write_bytes(cert.public_bytes(self.ser.Encoding.PEM))

    def make_leaf(
        self,
        ca_key_path: Path,
        ca_cert_path: Path,
        key_path: Path,
        cert_path: Path,
        cn: str,
        sans: list[str],
        days: int,
    ) -> None:
        x = self.x509
        ca_key = self.ser.load_pem_private_key(ca_key_path.read_bytes(), password=None)
        ca_cert = x.load_pem_x509_certificate(ca_cert_path.read_bytes())
        key = self._key(key_path)
        dns, ips = _split_sans(sans)
        alt = [x.DNSName(d) for d in dns] + [x.IPAddress(ipaddress.ip_address(i)) for i in ips]
        cert = (
            self._builder(self._name(cn), ca_cert.subject, key.public_key(), days)
            .add_extension(x.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x.KeyUsage(
                    digital_signature=True,
                    key_cert_sign=False,
                    crl_sign=False,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=True,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(
                x.ExtendedKeyUsage([self.EKU.SERVER_AUTH, self.EKU.CLIENT_AUTH]), critical=False
            )
            .add_extension(x.SubjectAlternativeName(alt), critical=False)
            .add_extension(
                x.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
            )
            .sign(ca_key, self.hashes.SHA256())
        )
        cert_path.write_bytes(cert.public_bytes(self.ser.Encoding.PEM))


class OpensslBackend:
    """Certificates through the ``openssl`` command (no Python package needed)."""

    name = "openssl"

    def __init__(self):
        exe = shutil.which("openssl")
        if not exe:
            raise RuntimeError("neither the cryptography package nor openssl is available")
        self.exe: str = exe

    def _run(self, *args: str) -> None:
        subprocess.run([self.exe, *args], check=True, capture_output=True, timeout=60)

    def _key(self, path: Path) -> None:
        if path.exists():
            return
        self._run(
            "genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path)
        )
        os.chmod(path, 0o600)

    def make_ca(self, key_path: Path, cert_path: Path, days: int) -> None:
        self._key(key_path)
        self._run(
            "req",
            "-x509",
            "-new",
            "-key",
            str(key_path),
            "-sha256",
            "-days",
            str(days),
            "-subj",
            "/O=AME/CN=AME CA",
            "-addext",
            "basicConstraints=critical,CA:TRUE,pathlen:0",
            "-addext",
            "keyUsage=critical,digitalSignature,keyCertSign,cRLSign",
            "-out",
            str(cert_path),
        )

    def make_leaf(
        self,
        ca_key_path: Path,
        ca_cert_path: Path,
        key_path: Path,
        cert_path: Path,
        cn: str,
        sans: list[str],
        days: int,
    ) -> None:
        self._key(key_path)
        dns, ips = _split_sans(sans)
        alt = ",".join([f"DNS:{d}" for d in dns] + [f"IP:{i}" for i in ips])
        ext = (
            "basicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature,keyAgreement\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
            f"subjectAltName={alt}\n"
        )
        with tempfile.TemporaryDirectory() as tmp:
            csr, extfile = Path(tmp) / "leaf.csr", Path(tmp) / "leaf.ext"
            extfile.write_text(ext)
            self._run(
                "req", "-new", "-key", str(key_path), "-subj", f"/O=AME/CN={cn}", "-out", str(csr)
            )
            self._run(
                "x509",
                "-req",
                "-in",
                str(csr),
                "-CA",
                str(ca_cert_path),
                "-CAkey",
                str(ca_key_path),
                "-CAcreateserial",
                "-sha256",
                "-days",
                str(days),
                "-extfile",
                str(extfile),
                "-out",
                str(cert_path),
            )
        serial = ca_cert_path.with_suffix(".srl")
        if serial.exists():
            serial.unlink()


def make_backend(prefer: str = "auto"):
    if prefer in ("auto", "cryptography"):
        try:
            return CryptographyBackend()
        except ImportError:
            if prefer == "cryptography":
                raise
    return OpensslBackend()


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


# --------------------------------------------------------------------------- users, configs


def read_users(path: Path) -> dict[str, str]:
    users: dict[str, str] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            user, sep, pwd = line.strip().partition(":")
            if sep and user:
                users[user] = pwd
    return users


def write_users(path: Path, hosts: list[str], keep: dict[str, str]) -> dict[str, str]:
    users = dict(keep)
    for h in hosts:
        users.setdefault(h, secrets.token_urlsafe(18))
    _write_private(path, "".join(f"{u}:{p}\n" for u, p in users.items()).encode())
    return users


def host_zenoh_config(prefix: Path, host: str, password: str) -> dict:
    """What every process on ``host`` merges into its Zenoh config (a client of the router)."""
    return {
        "scouting": {"multicast": {"enabled": False}},
        # a client waits up to 30 s for the router (started on another host, maybe later)
        "connect": {"timeout_ms": {"router": -1, "peer": -1, "client": 30000}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(prefix / "ca.pem"),
                    "connect_certificate": str(prefix / f"{host}.pem"),
                    "connect_private_key": str(prefix / f"{host}.key"),
                    "enable_mtls": True,
                }
            },
            "auth": {"usrpwd": {"user": host, "password": password}},
        },
    }


def router_zenoh_config(prefix: Path, acl: dict, host: str = ROUTER_HOST) -> dict:
    """The router's config: TLS listener (mTLS), user dictionary, access control."""
    return {
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(prefix / "ca.pem"),
                    "listen_certificate": str(prefix / f"{host}.pem"),
                    "listen_private_key": str(prefix / f"{host}.key"),
                    "enable_mtls": True,
                }
            },
            "auth": {"usrpwd": {"dictionary_file": str(prefix / "users.txt")}},
        },
        "access_control": acl,
    }


def _dump(path: Path, obj: dict, header: str, private: bool = False) -> None:
    text = f"// {header}\n// Written by `ame certs`; run it again rather than editing.\n"
    text += json.dumps(obj, indent=2) + "\n"
    if private:
        _write_private(path, text.encode())
    else:
        path.write_text(text)


# --------------------------------------------------------------------------- command


def parse_sans(items: list[str]) -> dict[str, list[str]]:
    extra: dict[str, list[str]] = {}
    for item in items:
        host, sep, names = item.partition("=")
        if not sep or not host or not names:
            raise ValueError(f"--san takes HOST=NAME[,NAME...] (got {item!r})")
        extra.setdefault(host, []).extend(n for n in names.split(",") if n)
    return extra


def generate(
    out: Path,
    hosts: list[str],
    extra_sans: dict[str, list[str]] | None = None,
    days: int = 825,
    force: bool = False,
    acl_path: Path | None = DEFAULT_ACL,
    prefix: Path | None = None,
    backend: str = "auto",
) -> dict:
    """Write everything into ``out``; returns a summary (backend, files, users)."""
    extra_sans = extra_sans or {}
    unknown = sorted(set(extra_sans) - set(hosts))
    if unknown:
        raise ValueError(f"--san names a host that is not generated: {unknown[0]!r}")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    if force:
        for p in out.iterdir():
            if p.suffix in (".pem", ".key", ".json5") or p.name == "users.txt":
                p.unlink()
    be = make_backend(backend)
    ca_key, ca_cert = out / "ca.key", out / "ca.pem"
    if not (ca_key.exists() and ca_cert.exists()):
        ca_cert.unlink(missing_ok=True)
        be.make_ca(ca_key, ca_cert, days)
    for h in hosts:
        sans = list(dict.fromkeys([h, "localhost", "127.0.0.1", *extra_sans.get(h, [])]))
        be.make_leaf(ca_key, ca_cert, out / f"{h}.key", out / f"{h}.pem", h, sans, days)
    users = write_users(out / "users.txt", hosts, read_users(out / "users.txt"))
    prefix = Path(prefix) if prefix else out.resolve()
    for h in hosts:
        _dump(
            out / f"{h}-zenoh.json5",
            host_zenoh_config(prefix, h, users[h]),
            f"Zenoh settings for every process on the {h} host.",
            private=True,
        )
    if ROUTER_HOST in hosts:
        acl = read_json5(acl_path) if acl_path else {"enabled": False}
        _dump(
            out / "router-zenoh.json5",
            router_zenoh_config(prefix, acl),
            "Zenoh settings of the router on the mapping host.",
        )
    return {
        "backend": be.name,
        "out": str(out),
        "hosts": hosts,
        "files": sorted(p.name for p in out.iterdir()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="ame certs",
        description=__doc__.split("\n\n")[0],
        epilog="See docs/deploy.md for where each file goes.",
    )
    p.add_argument(
        "--out",
        "-o",
        default=str(REPO_ROOT / "secrets"),
        help="output folder (default: secrets/ in the repository)",
    )
    p.add_argument(
        "--hosts",
        default=",".join(DEFAULT_HOSTS),
        help=f"comma-separated host names (default: {','.join(DEFAULT_HOSTS)})",
    )
    p.add_argument(
        "--san",
        action="append",
        default=[],
        metavar="HOST=NAME[,NAME]",
        help="more DNS names or IP addresses for a host's certificate (repeatable)",
    )
    p.add_argument("--days", type=int, default=825, help="validity in days (default 825)")
    p.add_argument(
        "--acl", default=str(DEFAULT_ACL), help="json5 file with the router's access_control object"
    )
    p.add_argument(
        "--prefix",
        help="folder the files will live in on the hosts "
        "(default: the output folder's absolute path)",
    )
    p.add_argument("--backend", choices=("auto", "cryptography", "openssl"), default="auto")
    p.add_argument("--force", action="store_true", help="replace the CA, keys and passwords")
    args = p.parse_args(argv)
    hosts = [h for h in args.hosts.split(",") if h]
    bad = [h for h in hosts if not h.replace("-", "").replace("_", "").isalnum()]
    if not hosts or bad:
        p.exit(2, f"ame certs: host names must be letters, digits, '-' or '_' (got {bad})\n")
    try:
        summary = generate(
            Path(args.out),
            hosts,
            parse_sans(args.san),
            args.days,
            args.force,
            Path(args.acl) if args.acl else None,
            Path(args.prefix) if args.prefix else None,
            args.backend,
        )
    except (ValueError, RuntimeError, subprocess.CalledProcessError) as exc:
        p.exit(2, f"ame certs: {exc}\n")
    print(
        f"wrote {', '.join(summary['files'])} to {summary['out']} (backend: {summary['backend']})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
