"""The documentation's promises about itself: every curated figure says where it came from, the
links between the documents resolve, and the README stays an introduction."""
import json
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIGURES = ROOT / 'docs' / 'figures'


def test_every_curated_figure_names_command_commit_and_machine():
    files = [p for p in FIGURES.rglob('*')
             if p.is_file() and not p.name.endswith('.provenance.json')]
    assert files
    for path in files:
        provenance = path.with_name(path.stem + '.provenance.json')
        assert provenance.exists(), f'{path.relative_to(ROOT)} has no {provenance.name}'
        data = json.loads(provenance.read_text())
        assert data['file'] == path.name
        assert data['command'] and data['machine']
        assert re.fullmatch(r'[0-9a-f]{40}', data['commit']), provenance


def test_links_between_documents_resolve():
    for doc in [ROOT / 'README.md', *(ROOT / 'docs').glob('*.md')]:
        for target in re.findall(r'\]\(([^)#]+)\)', doc.read_text()):
            if '://' in target:
                continue
            assert (doc.parent / target).exists(), f'{doc.name}: broken link {target}'


def test_readme_is_short():
    assert len((ROOT / 'README.md').read_text().splitlines()) <= 200
