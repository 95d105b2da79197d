"""`magbench new-estimator`: the generated plug-in installs in a fresh venv and passes its own tests
there (magbench and its dependencies come from this environment: no downloads)."""

import site
import subprocess
import sys
import sysconfig

from magbench import scaffold
from magbench.cli import main


def test_scaffold_installs_and_passes_its_own_tests_in_a_fresh_venv(tmp_path):
    pkg = tmp_path / "my-estimator"
    assert main(["new-estimator", "my-estimator", "--dir", str(pkg)]) == 0
    for rel in ("pyproject.toml", "my_estimator/estimator.py", "tests/test_estimator.py", "ci.sh"):
        assert (pkg / rel).is_file(), rel
    ci = (pkg / "ci.sh").read_text()
    assert "pytest" in ci and "magbench compare my_estimator.estimator:MyEstimator --seeds 3" in ci
    subprocess.run(["bash", "-n", str(pkg / "ci.sh")], check=True)
    source = (pkg / "my_estimator" / "estimator.py").read_text()
    assert "options = (Option(" in source and "----------" not in source  # declared once, rendered by the base

    # A fresh venv that sees the packages of the environment running this test, as a layer under
    # its own: `--system-site-packages` would give the *base* interpreter's (when this one is itself
    # a venv, its setuptools, wheel and magbench are not there). addsitedir also reads their .pth
    # files (an editable magbench install is one).
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    venv_site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                               capture_output=True, text=True, check=True).stdout.strip()
    ours = dict.fromkeys([*site.getsitepackages(), site.getusersitepackages(), sysconfig.get_path("purelib")])
    with open(f"{venv_site}/_running_env.pth", "w") as pth:
        pth.write("".join(f"import site; site.addsitedir({d!r})\n" for d in ours if d != venv_site))

    def run(*args, cwd=None):
        r = subprocess.run([str(python), *args], cwd=cwd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"{' '.join(args)}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        return r.stdout

    # pip, setuptools and wheel (the test extra) and magbench from this environment; nothing fetched.
    run("-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index", "-q", "-e", str(pkg))
    prefix, module, *used = run("-c", "import magbench, my_estimator, setuptools, sys; print(sys.prefix); "
                                "print(my_estimator.__file__); print(magbench.__file__); print(setuptools.__file__)"
                                ).split()
    assert prefix == str(venv) and module == str(pkg / "my_estimator" / "__init__.py")
    import setuptools  # the build used this environment's setuptools, not the base interpreter's

    import magbench

    assert used == [magbench.__file__, setuptools.__file__], used
    out = run("-m", "pytest", "-q", "-p", "no:cacheprovider", "tests", cwd=pkg)
    assert "2 passed" in out, out
    out = run("-c", "from my_estimator import MyEstimator as E\nprint(E.__doc__)\ntry:\n    E(decimate=0)\n"
              "except ValueError as exc:\n    print(exc)")
    assert "Parameters\n----------\nsolver : {'lstsq', 'qr'}, default 'lstsq'" in out, out
    assert "decimate must be an integer >= 1, got 0" in out, out


def test_scaffold_refuses_a_non_empty_folder_and_a_bad_name(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "file").write_text("x")
    assert main(["new-estimator", "fine-name", "--dir", str(tmp_path / "taken")]) == 2
    assert main(["new-estimator", "Bad Name!", "--dir", str(tmp_path / "new")]) == 2
    assert main(["new-estimator", "numpy", "--dir", str(tmp_path / "new")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(line.startswith("magbench: error: ") for line in lines), lines
    assert "exists and is not an empty folder" in lines[0] and "NAME: 'Bad Name!'" in lines[1] and "shadow" in lines[2]
    assert not (tmp_path / "new").exists()


def test_scaffold_names():
    assert scaffold.names("my-est") == ("my_est", "MyEst")
    assert scaffold.names("robust_vmf2") == ("robust_vmf2", "RobustVmf2")
